name: default  # the same results folder: the default grid's runs are reused
description: >
  The default grid with a third arm: GAP anchored on 2,000 of Can's own reset scenes
  (proxy.frames: resets: one reset frame per seed 0-1999 and the can's mask, no expert and
  no actions; all 16 keypoints a camera on the can) instead of 30 Lift demos, the
  StackCube recipe (stack_cube_ee_scenes_5seeds: GAP on scenes 48/300 against SS 9/300).
  On Can the Lift-anchored GAP is level with SS (default_8seeds: +0.03 [-0.10, +0.16]),
  and the placement probe finds that the Lift adapter, kept frozen, reads the can's x/y
  no better than a guess-level 4.2 cm from 30 scenes (from scratch 1.5 cm;
  docs/results/default/probe/). The question: does an adapter anchored on the can itself
  give GAP a lead on Can? The Lift-GAP and SS runs are the default grid's and, for seeds
  3-4, default_8seeds' (the same run ids and held-out episodes: listed so that the report
  holds all three arms). Settings
  otherwise the default grid's (ImageNet EfficientNet-Lite0 frozen, 30 demos, the first
  2,000 steps of the 16,000-step schedule, 30 held-out episodes).
extends: [default]
axes:
  task: [can]
  num_demos: [30]
  seed: [0, 1, 2, 3, 4]  # seeds 3-4's Lift-GAP and SS runs are default_8seeds'
  _arm:
    - {method: gap, proxy: {task: can, entities: [can], frames: resets, num_demos: 2000}}
    - {method: gap}  # the default grid's Lift-anchored GAP
    - {method: ss}
