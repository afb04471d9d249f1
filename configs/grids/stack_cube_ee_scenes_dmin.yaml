name: stack_cube_ee_scenes_dmin
description: >
  Is GAP's div spacing too large for StackCube's cubes? delta_min 0.15 (the paper's, in the
  [-1, 1] image plane) exceeds a cube's diameter in the 84 px agentview (about 10 px, radius
  0.045: bench/mask_sizes.py), so the full loss keeps only 6% of the cubes' agentview keypoints
  on them, and without div they bunch (stack_cube_ee_scenes_loss). Pre-trained with
  delta_min 0.05 instead, on-mask rises to 0.30 (agentview) / 0.57 (wrist) at spacing 0.045 /
  0.07 (docs/results/stack_cube/scenes_loss/delta_min/). Otherwise stack_cube_ee_scenes_5seeds'
  GAP runs: 100 demos, GAP anchored on 2,000 StackCube reset scenes and fine-tuned, 8k steps;
  the delta_min 0.15 runs are those (copy their records from docs/results/stack_cube/scenes/runs/
  into this results folder first), so each seed adds one training, then
  `bench/more_episodes.py --total 60`.
extends: [stack_cube_ee_scenes_5seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2]
  _arm:  # the first is the 5seeds grid's GAP run as written there (delta_min 0.15 by default)
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000,
                            delta_min: 0.05}}
  num_demos: [100]
