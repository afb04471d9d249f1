name: curve
description: >
  Success against training steps for GAP and ss on Can (30 demos), the default grid's
  settings otherwise: one 8,000-step run per method (seed 0) on the first half of the
  default grid's 16,000-step cosine learning-rate schedule (train.schedule_steps), whose
  EMA policy is kept at 2k, 4k and 6k steps and evaluated on the same 20 episodes
  (seeds 100000+) as the final one. A snapshot is a checkpoint of the long run, not a run
  trained to that budget; the 2k snapshot is the default grid's seed-0 policy. 8k steps is
  four times the default grid's budget; a 16k-step curve costs about 3 h on 2 cores.
extends: [default]
base:
  train: {steps: 8000, snapshot_at: [2000, 4000, 6000], checkpoint_every: 1000}
  eval: {episodes: 20}
axes:
  task: [can]
  method: [gap, ss]
  num_demos: [30]
  seed: [0]
