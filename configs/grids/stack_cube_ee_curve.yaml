name: stack_cube_ee_curve
description: >
  The curve grid on StackCube driven by end-effector deltas (stack_cube_ee:
  pd_ee_delta_pose, 7-D action relative to where the hand is), for GAP and ss. The
  motion-planning demos are converted to that controller closed loop on a twin env
  (ManiSkill's from_pd_joint_pos), as ManiSkill's own Diffusion Policy baselines train.
  The question: whether the 0/20 at every point of stack_cube_curve (absolute joint
  targets, whose per-chunk errors of ~1 degree already break a replayed demo,
  docs/results/stack_cube/) comes from that action space, and which budget a StackCube
  comparison then needs. The curve grid's settings otherwise: one 8,000-step run per
  method (seed 0), EMA snapshots at 2k, 4k and 6k steps evaluated on the same 20 episodes
  as the final policy; GAP's adapter is the default grid's, pre-trained on Lift. About
  75 min with 2 workers on a 2-core CPU.
extends: [curve]
axes:
  task: [stack_cube_ee]
  method: [ss, gap]
  num_demos: [30]
  seed: [0]
