name: default  # same results folder as the default grid: its 30-demo runs are reused
description: >
  The default grid's eight 30-demo seeds (default_8seeds) beside the same comparison at
  15 demos, the paper's lowest Table I column (Can: GAP 0.62 vs VC-1 + SS 0.49). Everything
  else is the default grid's: ImageNet EfficientNet-Lite0, pretrained and frozen; 2,000 of
  16,000 cosine-scheduled steps; 30 evaluation episodes per run. The 15-demo runs read the
  first 15 of the same 30 recorded Can demos, so they add no collection, only a feature
  cache of those 15 demos (about 3 min); each GAP/SS pair took about 22 minutes with 2
  workers on a 2-core CPU. Measured there (docs/results/default/README.md): GAP 70/150,
  SS 67/150, GAP - SS = +0.020 [-0.133, +0.160] at 15 demos.
extends: [default]
axes:
  task: [can]
  num_demos: [30]
  seed: [0, 1, 2, 3, 4, 5, 6, 7]
  method: [gap, ss]
include:
  - num_demos: 15
    axes:
      seed: [0, 1, 2, 3, 4]  # seeds before methods: GAP/SS pairs first
      method: [gap, ss]
