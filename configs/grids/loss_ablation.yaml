name: loss_ablation
description: >
  Table III: GAP (VC-1) on Square with 30 demos, pre-trained with each of the 7
  non-empty subsets of {center, spread, div}; 3 seeds (21 runs).
extends: [paper]
base:
  task: square
  method: gap
  backbone: vc1
  num_demos: 30
axes:
  proxy.terms:
    - [center, spread, div]
    - [center, div]
    - [center, spread]
    - [spread, div]
    - [center]
    - [spread]
    - [div]
  seed: [0, 1, 2]
report: {paper: [loss]}
