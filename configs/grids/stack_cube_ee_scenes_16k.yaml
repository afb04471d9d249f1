name: stack_cube_ee_scenes_16k
description: >
  stack_cube_ee_scenes_3seeds' GAP-on-scenes and SS arms, seed 0, trained through the
  whole 16,000-step schedule instead of its first 8,000, with EMA snapshots at 4k, 8k and
  12k evaluated on the grid's 20 held-out episodes. The question: over 3 seeds x 60
  episodes at 8k (ImageNet EfficientNet-Lite0, pretrained, frozen) GAP stacked 29/180 =
  0.16 [0.11, 0.22] against SS's 5/180 = 0.03 [0.01, 0.06], and GAP's first-20 count rose from
  4/60 at 4k to 11/60 at 8k, so the budget was not saturated; does the second half of the
  schedule raise GAP, SS, or both? The 8k snapshot is the same point of the same schedule
  as the 8k runs' final policies (a check of the snapshots). About 80 min per run with
  two workers on a 2-core CPU; runs resume from their checkpoints (every 1,000 steps).
extends: [stack_cube_ee_scenes_3seeds]
base:
  train: {steps: 16000, snapshot_at: [4000, 8000, 12000]}
axes:
  task: [stack_cube_ee]
  seed: [0]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
  num_demos: [100]
