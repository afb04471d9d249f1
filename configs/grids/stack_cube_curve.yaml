name: stack_cube_curve
description: >
  Success against training steps on StackCube (30 demos) for the from-scratch spatial
  softmax (ss), with the two proprio layouts: stack_cube (TCP pose and fingers, 9-D) and
  stack_cube_joints (the same, then the 7 arm joint positions, 16-D). The policy's actions
  are absolute joint targets (pd_joint_pos); the question is whether seeing the joints they
  are set against is what the 2,000-step pilot lacked (GAP 0/30, ss 0/30 with the 9-D
  proprio, docs/results/stack_cube/), and which budget a StackCube comparison of GAP and
  ss then needs. The curve grid's settings otherwise: one 8,000-step run per task
  (seed 0), EMA snapshots at 2k, 4k and 6k steps evaluated on the same 20 episodes as the
  final policy. About 80 min with 2 workers on a 2-core CPU (estimated from the
  2,000-step runs: 2.2 training steps/s per worker, 20 env steps/s in evaluation).
extends: [curve]
axes:
  task: [stack_cube, stack_cube_joints]
  method: [ss]
  num_demos: [30]
  seed: [0]
