name: default  # same results folder as the default grid: GAP and SS runs of the same seeds sit beside these
description: >
  AFA (attentive pooling over the frozen backbone's cells, trained from scratch) beside
  default_15demos' GAP and SS runs at 15 demos (reused when done), the paper's headline
  column (Can, 15 demos: GAP 0.62, AFA 0.46): the same five seeds and evaluation episodes,
  so the report pairs AFA with both. Everything else is the default grid's:
  ImageNet EfficientNet-Lite0, pretrained and frozen; 2,000 of 16,000 cosine-scheduled
  steps; 30 evaluation episodes per run.
extends: [default]
axes:
  task: [can]
  num_demos: [15]
  seed: [0, 1, 2, 3, 4]
  method: [gap, ss, afa]
