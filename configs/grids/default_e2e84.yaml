name: default  # same results folder as the default grid: default_15demos' GAP and SS runs are reused
description: >
  Table I's E-E arm on Can at 15 demos as it fits a 2-core CPU: default_e2e with the
  trained backbone reading the frames at their own 84 px (a 6 x 6 map at stride 16, as
  Diffusion Policy's E-E ResNet reads its 76-84 px crops) instead of upsampled to the frozen
  arms' 168 px. An E-E step at batch 64 then takes 1.8 s on the 2-core CPU instead of 17.4 s
  (bench/perf.py --only e2e), about 1 h a run. Beside default_15demos' GAP and SS runs (the
  same five seeds and evaluation episodes; copy their records from
  docs/results/default/runs/can-*-n15-* into results/default/ first, then only the E-E runs
  train). The backbone is the default grid's ImageNet EfficientNet-Lite0, pretrained, here
  trained with the policy, its BatchNorms swapped for GroupNorms; everything else is the
  default grid's (2,000 of 16,000 cosine-scheduled steps, 30 evaluation episodes per run).
extends: [default]
axes:
  task: [can]
  num_demos: [15]
  seed: [0, 1, 2, 3, 4]
  method: [gap, ss]
include:
  - method: e2e
    num_demos: 15
    backbone_kwargs: {input_size: 84}
    axes: {seed: [0, 1, 2, 3, 4]}
