name: default  # same results folder as the default grid: default_15demos' GAP and SS runs are reused
description: >
  E-E (the backbone fine-tuned end to end with the policy, BatchNorm swapped for GroupNorm
  as in Diffusion Policy) beside default_15demos' GAP and SS runs at 15 demos, the paper's
  headline column (Can, 15 demos: GAP 0.62, E-E 0.55): the same five seeds and evaluation
  episodes, so the report pairs E-E with both. The backbone is the default grid's ImageNet
  EfficientNet-Lite0, pretrained, here trained rather than frozen; everything else is the
  default grid's (2,000 of 16,000 cosine-scheduled steps, 30 evaluation episodes per run).
  For a GPU machine: on the 2-core CPU an E-E step at batch 64 takes 17.4 s (the frozen
  arms' 0.21 s), so one run is about 9.6 h (bench/perf.py --only e2e, docs/gpu.md).
extends: [default]
axes:
  task: [can]
  num_demos: [15]
  seed: [0, 1, 2, 3, 4]
  method: [gap, ss, e2e]
