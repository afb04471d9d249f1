name: default  # same results folder as the default grid: its three seeds' runs are reused
description: >
  The default grid with five more training seeds (3 to 7), aiming at a GAP - SS interval
  within +-0.15. Measured on a 2-core CPU machine (docs/results/default/README.md): the
  paired bootstrap gave +-0.17 with 3 seeds x 30 episodes and +-0.20 with 4 (seed 3's gap
  was the largest), so at that spread +-0.15 takes about 8 seeds; the 8 seeds gave +-0.133
  (GAP - SS = +0.033 [-0.104, +0.163]). Each added seed costs one GAP/SS pair, about
  25 minutes there, so this grid does not fit the default grid's 90 minutes on such a
  machine; running it after `make grid` adds only the five new pairs (about 2 h).
extends: [default]
axes:
  task: [can]
  num_demos: [30]
  seed: [0, 1, 2, 3, 4, 5, 6, 7]
  method: [gap, ss]
