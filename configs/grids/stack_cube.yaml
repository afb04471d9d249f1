name: stack_cube
description: >
  The default grid's comparison on ManiSkill3 StackCube, the paper's widest Table I gap
  (30 demos: GAP 0.61 vs VC-1 + SS 0.28) and a simulator shift from the robosuite Lift
  proxy (the paper's main-table setting). Everything else is the default grid's: the same
  GAP adapter pre-trained on Lift, ImageNet EfficientNet-Lite0 pretrained and frozen,
  30 scripted demos, 2,000 of 16,000 cosine-scheduled steps, 30 evaluation episodes per
  run at the task's 250-step limit.
extends: [default]
axes:
  task: [stack_cube]
  num_demos: [30]
  seed: [0, 1, 2]  # seeds before methods: GAP/SS pairs first
  method: [gap, ss]
