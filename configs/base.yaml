# Shared run-config defaults; grid files merge their `base:` over this (`extends: [base]`).
# Keys follow the gap_rl.experiment run-config contract (see docs/grid.md).
task: can
method: gap
backbone: vc1
weights: pretrained          # null = random init (reported as such), "pretrained", or a checkpoint path
num_demos: 30
seed: 0
proxy:
  task: lift
  num_demos: 100
  steps: 10000
  terms: [center, spread, div]
  batch_size: 64
data:
  image_size: 84
  total_demos: 50
adapter:
  num_keypoints: 16
  hidden_channels: 256
policy:
  down_dims: [256, 512, 1024]
  history: 2
  horizon: 16
  execute: 8
train:
  steps: 3000
  batch_size: 64
  lr: 3.0e-4
  checkpoint_every: 500
eval:
  episodes: 20
  seed: 100000
