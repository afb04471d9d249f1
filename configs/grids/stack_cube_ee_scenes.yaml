name: stack_cube_ee_scenes
description: >
  GAP pre-trained on 2,000 of StackCube's own reset scenes (proxy.frames: resets: one
  reset frame per seed 0-1999, the cubes' masks, no expert and no actions; about 0.15 s a
  scene on a CPU), then the 100-demo stack_cube_ee policy, once with the adapter
  fine-tuned (gap) and once kept frozen (gap_frozen), next to SS (the adapter from
  scratch) at the same budget. The question: the placement probe
  (bench/placement_probe.py, docs/results/stack_cube/) reads held-out cube positions to
  3.8 cm from 100 scenes and 1.2 cm from 1,600, and a GAP adapter anchored on 30
  StackCube demos' frames reads them best when frozen (2.0 cm); do many more placements
  in GAP's pre-training let the policy stack cubes it has not seen (every earlier arm:
  0/20 held out)? Settings otherwise stack_cube_ee_proxy's (ImageNet EfficientNet-Lite0
  frozen, seed 0, 8,000 steps of the 16,000-step schedule, the same 20 held-out episodes),
  with one EMA snapshot at 4k.
extends: [stack_cube_ee_proxy]
base:
  train: {snapshot_at: [4000]}
axes:
  task: [stack_cube_ee]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: gap_frozen, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}  # the from-scratch reference at the same budget and snapshot (stack_cube_ee_100's SS: 0/20 at 4k and 8k)
  num_demos: [100]
  seed: [0]
