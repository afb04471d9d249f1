name: stack_cube_ee_scenes  # the same results folder: seed 0's gap and ss runs are reused
description: >
  stack_cube_ee_scenes' fine-tuned GAP arm (pre-trained on 2,000 StackCube reset scenes)
  and its SS reference with two more training seeds (1, 2), so that "GAP on scenes vs SS"
  has a spread over training seeds and not only over episodes. Seed 0 gave GAP 8/60 and
  SS 2/60 held out (+0.10 [-0.00, +0.21]; docs/results/stack_cube/README.md). The adapter
  is the same for every seed (proxy.seed is its own), so each seed adds one GAP/SS pair of
  8,000-step trainings: about 75 minutes each with two workers on a 2-core CPU machine.
  The seed axis comes first so that the pairs run seed by seed.
extends: [stack_cube_ee_scenes]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
  num_demos: [100]
