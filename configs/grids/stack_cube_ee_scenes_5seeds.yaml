name: stack_cube_ee_scenes  # the same results folder: seeds 0-2's gap and ss runs are reused
description: >
  stack_cube_ee_scenes_3seeds with training seeds 3 and 4 added, so that the GAP-on-scenes
  vs SS difference rests on five training seeds. Over seeds 0-2 x 60 held-out episodes
  (ImageNet EfficientNet-Lite0, pretrained, frozen; 8k steps) GAP stacked 29/180 = 0.16
  [0.11, 0.22] and SS 5/180 = 0.03 [0.01, 0.06], GAP - SS = +0.13 [+0.04, +0.23] (paired
  bootstrap over seeds and episodes); per seed GAP 8, 10, 11/60 and SS 2, 3, 0/60. Two more
  seeds test whether that spread over seeds holds. The adapter is the same for every seed;
  each new seed adds one GAP/SS pair of 8,000-step trainings, about 75 minutes a pair with
  two workers on a 2-core CPU, then `bench/more_episodes.py --total 60`.
extends: [stack_cube_ee_scenes_3seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2, 3, 4]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
  num_demos: [100]
