name: stack_cube_ee_scenes  # the same results folder: the 5seeds grid's GAP and SS runs are reused
description: >
  AFA (attentive pooling over the frozen backbone's cells, trained from scratch) beside
  stack_cube_ee_scenes_5seeds' GAP-on-scenes and SS runs: Table I's third frozen-backbone
  arm on StackCube (the paper, 50 demos: GAP 0.80, AFA 0.44 with R3M, VC-1 + SS 0.63). Here
  100 stack_cube_ee demos, where both reused arms stack (5 seeds x 60 held-out episodes:
  GAP 48/300, SS 9/300), so AFA can be ordered against each; ImageNet EfficientNet-Lite0,
  pretrained and frozen; 8k of the 16k-step schedule. The same seeds and evaluation
  episodes, so the report pairs AFA with both. Each seed adds one AFA training (slower than
  SS: the pooler attends over every cell), then `bench/more_episodes.py --total 60`.
extends: [stack_cube_ee_scenes_5seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2, 3, 4]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
    - {method: afa}
  num_demos: [100]
