name: default
description: >
  What a fresh 2-core CPU machine runs in about an hour: GAP pre-training on the Lift
  proxy, then Can with GAP vs. an unregularised spatial-softmax adapter, 30 demos,
  2 seeds, 20 evaluation episodes each. 84 px images and a truncated ResNet-18;
  pretrained weights cannot be downloaded here, so backbones are RANDOMLY INITIALISED
  and the report says so: these numbers are not comparable to the paper's.
extends: [base]
base:
  backbone: resnet18
  backbone_kwargs: {stages: 3, input_size: 84}   # first 3 ResNet stages: 256 x 6 x 6 at 84 px
  weights: null
  proxy: {task: lift, num_demos: 30, steps: 1000, batch_size: 32}
  data: {image_size: 84, total_demos: 30}
  adapter: {num_keypoints: 16, hidden_channels: 64}
  policy: {down_dims: [64, 128, 256]}
  train: {steps: 2000, batch_size: 32, checkpoint_every: 250}
  eval: {episodes: 20}
axes:
  task: [can]
  method: [gap, ss]
  num_demos: [30]
  seed: [0, 1]
