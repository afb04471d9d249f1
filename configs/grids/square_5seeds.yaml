name: square_curve  # the same results folder: seed 0's gap and ss runs are reused
description: >
  square_curve with training seeds 1-4 added: GAP (the default grid's Lift adapter) vs SS
  on Square, 30 demos, 8,000 steps of the 16,000-step schedule with EMA snapshots at 2k,
  4k and 6k on the same 20 held-out episodes. The budget is the curve's: seed 0 gave 0/20
  for both arms at 2k, GAP 1, 3, 2 and SS 0, 2, 3 of 20 at 4k, 6k and 8k
  (docs/results/square/), so a Square comparison needs at least 6k steps here and, at
  rates near 0.1, several seeds; then bench/more_episodes.py --total 60 on the final
  policies. The seed axis comes first so that the pairs run seed by seed: about 40
  minutes a pair with two workers on a 2-core CPU machine.
extends: [square_curve]
axes:
  task: [square]
  num_demos: [30]
  seed: [0, 1, 2, 3, 4]
  method: [gap, ss]
