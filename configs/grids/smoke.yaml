name: smoke
description: >
  The default grid's code path in a few minutes: 2 runs (GAP, SS) on Can with 2 demos,
  a few training steps and 2 evaluation episodes. Checks the plumbing, not the method.
extends: [default]
base:
  num_demos: 2
  proxy: {num_demos: 2, steps: 5, batch_size: 4}
  data: {image_size: 64, total_demos: 2}
  backbone_kwargs: {input_size: 64}   # EfficientNet-Lite0 at stride 16: 112 x 4 x 4
  adapter: {num_keypoints: 8, hidden_channels: 16}
  policy: {down_dims: [16, 32, 64]}
  train: {steps: 5, batch_size: 4, checkpoint_every: 2, snapshot_at: [2]}   # a 2-point training-steps curve
  eval: {episodes: 2, max_episode_steps: 30}
axes:
  method: [gap, ss]
  seed: [0]
