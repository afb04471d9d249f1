name: stack_cube_ee_scenes_50demos
description: >
  Does GAP's lead on StackCube survive half the demos? stack_cube_ee_scenes_5seeds' GAP
  (anchored on 2,000 StackCube reset scenes, then fine-tuned) and SS arms, trained on the
  first 50 of the same 100 stack_cube_ee demos (data.total_demos stays 100, so no new
  collection, only a feature cache of those 50), the paper's top Table I column (StackCube:
  GAP 0.69, VC-1 + SS 0.33 at 50 demos). With 100 demos, over 5 seeds x 60 held-out
  episodes (ImageNet EfficientNet-Lite0, pretrained, frozen; 8k steps) GAP stacked 48/300
  = 0.16 [0.12, 0.21] and SS 9/300 = 0.03 [0.02, 0.06]; seeds 0-4 GAP 8, 10, 11, 13 and
  6/60, SS 2, 3, 0, 3 and 1/60. Those seeds' 100-demo pairs sit beside the new runs so that the
  report shows both columns (copy their run records from docs/results/stack_cube/scenes/runs/
  into this results folder: the same config hashes, skipped as done); seeds before arms,
  so that the new runs train seed by seed. Settings otherwise the 5-seed grid's
  (8,000 steps of the 16,000-step schedule, EMA snapshot at 4k, held-out seeds from
  100000); each 8k run takes 30-80 minutes on one core beside another (host and load), then
  `bench/more_episodes.py --total 60`.
extends: [stack_cube_ee_scenes_5seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2, 3, 4]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
  num_demos: [50, 100]
