name: square_curve  # the same results folder: square_scenes' and square_5seeds' runs are reused
description: >
  square_scenes with a fourth arm: GAP on the same 2,000 Square reset scenes with this
  library's `cover` term added to the paper's three (proxy.terms [center, spread, div,
  cover]: a two-sided chamfer distance between each keypoint group and its mask's pixels,
  weight 1.0). The placement probe (docs/results/square/probe/) found that the paper's
  targets (mask centroid, one area-based radius, keypoints kept apart) carry nothing of the
  nut's yaw, which Square needs; `cover` asks the keypoints onto the nut and over its whole
  shape, the handle too. The question: does an adapter anchored with it read the yaw, and
  does the policy gain from it? Settings otherwise square_scenes' (ImageNet
  EfficientNet-Lite0 frozen, 30 demos, 8,000 steps of the 16,000-step schedule, EMA
  snapshots at 2k/4k/6k, 20 held-out episodes, env seeds 100000-100019).
extends: [square_5seeds]
axes:
  task: [square]
  num_demos: [30]
  seed: [4, 3, 0, 1, 2]
  _arm:
    - {method: gap, proxy: {task: square, entities: [square_nut], frames: resets, num_demos: 2000,
                            terms: [center, spread, div, cover]}}
    - {method: gap, proxy: {task: square, entities: [square_nut], frames: resets, num_demos: 2000}}
    - {method: gap}  # square_5seeds' Lift-anchored GAP
    - {method: ss}
