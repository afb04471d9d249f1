name: stack_cube_ee_scenes  # the same results folder: seeds 0-1's gap-on-StackCube-scenes and ss runs are reused
description: >
  Is it the number of scenes or the task they come from? stack_cube_ee_scenes' GAP adapter
  was anchored on 2,000 of StackCube's own reset scenes; here a third arm's adapter is
  anchored on 2,000 reset scenes of ManiSkill PlaceSphere (the same table, robot and
  cameras; groups robot and sphere, 8 keypoints each; frames and masks only), the paper's
  cheap cross-task proxy for StackCube, then fine-tuned on the same 100 StackCube demos.
  Earlier, PlaceSphere's 100 expert demos as the proxy gave 0/20 held out (seed 0,
  stack_cube_ee_proxy), and an adapter pre-trained on them read a held-out cube's x/y no
  better than one trained from scratch (bench/placement_probe.py). Seeds 0 and 1 beside
  those seeds' GAP-on-StackCube-scenes (8, 10 of 60) and SS (2, 3 of 60) runs, reused;
  the two new runs train side by side (about 45 min with two workers on a 2-core CPU),
  then `bench/more_episodes.py --total 60`. Settings otherwise stack_cube_ee_scenes_5seeds'
  (ImageNet EfficientNet-Lite0 pretrained and frozen, 8,000 steps of the 16,000-step
  schedule, EMA snapshot at 4k, held-out seeds from 100000).
extends: [stack_cube_ee_scenes_5seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
    - {method: ss}
    - {method: gap, proxy: {task: place_sphere, entities: [robot, sphere], frames: resets, num_demos: 2000}}
  num_demos: [100]
