name: curve
description: >
  Success against training steps for GAP and ss on Can (30 demos), the default grid's
  settings otherwise: one 16,000-step run per method (seed 0) whose EMA policy is kept
  at 2k, 4k, 8k and 12k steps and evaluated on the same 20 episodes (seeds 100000+) as
  the final one. The cosine learning-rate schedule spans the 16k steps, so an early
  snapshot is a checkpoint of the long run, not a run trained to that budget.
extends: [default]
base:
  train: {steps: 16000, snapshot_at: [2000, 4000, 8000, 12000], checkpoint_every: 1000}
  eval: {episodes: 20}
axes:
  task: [can]
  method: [gap, ss]
  num_demos: [30]
  seed: [0]
