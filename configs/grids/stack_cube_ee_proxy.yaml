name: stack_cube_ee_proxy
description: >
  The 100-demo stack_cube_ee runs with a third arm: GAP pre-trained on ManiSkill
  PlaceSphere (the same table and robot as StackCube, Table II's same-table proxy; its
  GAP groups supervise the robot and the sphere, 8 keypoints each) instead of robosuite
  Lift. The SS and Lift-GAP runs are stack_cube_ee_100's (the same run ids, measured
  there: 0/20 held out at every snapshot). The question: the adapter fine-tuned from
  scratch on 100 first frames reads a held-out cube's x/y only to about 4 cm
  (bench/placement_probe.py, docs/results/stack_cube/), so whether keypoints pre-trained
  to sit on the objects of a scene that looks like StackCube's let the policy place new
  cubes. Settings otherwise those of stack_cube_ee_100 (seed 0, 8,000 steps, EMA
  snapshots at 2k/4k/6k, the same 20 held-out episodes). The PlaceSphere arm alone
  (--only proxy.task=place_sphere) takes about 100 min with one worker on a 2-core CPU,
  18 min of it collecting the 100 demos.
extends: [stack_cube_ee_curve]
base:
  data: {total_demos: 100}
axes:
  task: [stack_cube_ee]
  _arm:
    - {method: ss}
    - {method: gap}
    - {method: gap, proxy: {task: place_sphere, entities: [robot, sphere]}}
  num_demos: [100]
  seed: [0]
