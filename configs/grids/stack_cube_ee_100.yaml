name: stack_cube_ee_curve
description: >
  stack_cube_ee_curve with 100 demonstrations as well as 30 (its own 100-demo file,
  collected the same way). The 30-demo runs are stack_cube_ee_curve's own (the same run
  ids, the same results folder), listed so the report sets both curves side by side. The
  question: the 30-demo policies succeed on the episodes they were shown (SS 4/10 on
  demo seeds at 8k) but 0/20 on held-out cube placements at every snapshot, so whether
  more placements seen in training is what the held-out episodes lack. Settings otherwise
  those of stack_cube_ee_curve (one 8,000-step run per method, seed 0, EMA snapshots at
  2k/4k/6k, the same 20 held-out episodes). The 100-demo pair took 94 min with 2 workers
  on a 2-core CPU, 18 min of it collecting the demos.
extends: [stack_cube_ee_curve]
axes:
  task: [stack_cube_ee]
  _demos:
    - {num_demos: 30, data: {total_demos: 30}}
    - {num_demos: 100, data: {total_demos: 100}}
  method: [ss, gap]
  seed: [0]
