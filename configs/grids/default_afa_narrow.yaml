name: default  # same results folder as default_afa: its GAP, SS and AFA runs are reused
description: >
  Is AFA's deficit at 15 demos its pooling or its width? default_afa found GAP 70/150, SS
  67/150 and AFA 21/150 on Can (ImageNet EfficientNet-Lite0, pretrained and frozen; 2,000
  of 16,000 steps; 5 seeds x 30 episodes), but that AFA hands the U-Net 768 values per
  camera against the keypoint adapters' 32 (16 keypoints x 2), so its policy trains 16.6M
  parameters against 5.9M. This adds AFA with a 32-wide output per camera (the same
  conditioning width as GAP and SS), beside default_afa's three arms on the same seeds and
  evaluation episodes, so the report pairs it with each.
extends: [default_afa]
axes:
  task: [can]
  num_demos: [15]
  seed: [0, 1, 2, 3, 4]
  _arm:
    - {method: gap}
    - {method: ss}
    - {method: afa}
    - {method: afa, adapter: {out_dim: 32}}
