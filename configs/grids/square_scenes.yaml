name: square_curve  # the same results folder: square_5seeds' runs are reused
description: >
  square_5seeds with GAP anchored on Square's own reset scenes instead of Lift demos
  (proxy.frames: resets: one reset frame per seed 0-1999 and the square nut's mask, no
  expert and no actions; all 16 keypoints a camera on the nut), the StackCube recipe
  (stack_cube_ee_scenes_5seeds: GAP on scenes 48/300 against SS 9/300). On Square the
  Lift-anchored GAP is level with SS (seeds 0-4 at 8k: 12/100 against 10/100). The
  question: does anchoring on the target task's own scenes give GAP the lead on Square
  that it gives on StackCube? The Lift-GAP and SS runs are square_5seeds' (the same run
  ids and held-out episodes: the grid lists them so that its report holds all three
  arms); seeds 3 and 4 come first because their SS runs trained on the
  Square demos this kind of machine rebuilds (content dd273fe4..., the report's
  training-demos table). Settings otherwise square_5seeds' (ImageNet EfficientNet-Lite0
  frozen, 30 demos, 8,000 steps of the 16,000-step schedule, EMA snapshots at 2k/4k/6k,
  20 held-out episodes, env seeds 100000-100019).
extends: [square_5seeds]
axes:
  task: [square]
  num_demos: [30]
  seed: [4, 3, 0, 1, 2]
  _arm:
    - {method: gap, proxy: {task: square, entities: [square_nut], frames: resets, num_demos: 2000}}
    - {method: gap}  # square_5seeds' Lift-anchored GAP
    - {method: ss}
