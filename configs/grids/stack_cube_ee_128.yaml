name: stack_cube_ee_128
description: >
  stack_cube_ee_100 at 128 px instead of 84 (both cameras), the Lite0 backbone reading
  256 px input at stride 16 (a 16 x 16 feature map instead of 11 x 11); GAP's Lift
  adapter is pre-trained again at that size. The question: the 100-demo policies'
  position commands on unseen demos are off by 2.4-4.7 times their error on training
  windows even when driven by the demonstrator's own observations
  (docs/results/stack_cube/README.md), and the cubes are 2-4 px wide in the 84 px agent
  view, so whether a finer view of the scene is what a new cube placement needs. Settings
  otherwise those of stack_cube_ee_100 (one 8,000-step run per method, seed 0, EMA
  snapshots at 2k/4k/6k, the same 20 held-out episodes). About 2.5 h with 2 workers on a
  2-core CPU; resumable.
extends: [stack_cube_ee_curve]
base:
  backbone_kwargs: {input_size: 256, out_stride: 16}
  data: {image_size: 128, total_demos: 100}
axes:
  task: [stack_cube_ee]
  method: [ss, gap]
  num_demos: [100]
  seed: [0]
