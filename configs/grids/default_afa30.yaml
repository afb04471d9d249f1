name: default  # same results folder as the default grid: GAP and SS runs of the same seeds sit beside these
description: >
  AFA at 30 demos beside default_8seeds' GAP and SS runs of seeds 0-4 (reused when done):
  default_afa's comparison with the default grid's demo count (the paper, Can, 30 demos:
  GAP 0.94, AFA 0.78, VC-1). The same five seeds and evaluation episodes, so the report
  pairs AFA with both. Everything else is the default grid's: ImageNet EfficientNet-Lite0,
  pretrained and frozen; 2,000 of 16,000 cosine-scheduled steps; 30 evaluation episodes
  per run. The five AFA runs take about 90 min with 2 workers on a 2-core CPU (AFA
  trains at 1.3 steps/s per worker there).
extends: [default]
axes:
  task: [can]
  num_demos: [30]
  seed: [0, 1, 2, 3, 4]
  method: [gap, ss, afa]
