name: stack_cube_curve
description: >
  Success against training steps for GAP and ss on StackCube (30 demos), the stack_cube
  grid's settings otherwise: the curve grid's one 8,000-step run per method (seed 0), EMA
  snapshots at 2k, 4k and 6k steps evaluated on the same 20 episodes as the final policy.
  At 2,000 steps both arms scored 0/30 (docs/results/stack_cube/); this curve is what picks
  a StackCube budget whose success can tell the arms apart. About 80 min with 2 workers on
  a 2-core CPU (estimated from the 2,000-step runs: 2.2 training steps/s per worker,
  20 env steps/s in evaluation).
extends: [curve]
axes:
  task: [stack_cube]
  method: [gap, ss]
  num_demos: [30]
  seed: [0]
