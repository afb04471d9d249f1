name: stack_cube_ee_curve
description: >
  stack_cube_ee_curve with 100 demonstrations instead of 30 (its own 100-demo file,
  collected the same way), in the same results folder so the report sets the 30- and
  100-demo curves side by side. The question: the 30-demo policies succeed on the
  episodes they were shown (SS 4/10 on demo seeds at 8k) but 0/20 on held-out cube
  placements at every snapshot, so whether more placements seen in training is what the
  held-out episodes lack. Settings otherwise those of stack_cube_ee_curve (one 8,000-step
  run per method, seed 0, EMA snapshots at 2k/4k/6k, the same 20 held-out episodes).
  About 17 min of collection plus 75 min of training and evaluation with 2 workers on a
  2-core CPU.
extends: [stack_cube_ee_curve]
base:
  data: {total_demos: 100}
axes:
  task: [stack_cube_ee]
  method: [ss, gap]
  num_demos: [100]
  seed: [0]
