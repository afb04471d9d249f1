name: stack_cube_ee_proxy
description: >
  The 100-demo stack_cube_ee runs with two more GAP arms, each pre-trained on another
  proxy instead of robosuite Lift: ManiSkill PlaceSphere (the same table and robot,
  Table II's same-table proxy; its GAP groups supervise the robot and the sphere, 8
  keypoints each) and StackCube's own scenes (the masks of the first 30 training demos'
  frames, no actions; groups cubeA and cubeB, 8 keypoints each: an upper bound on what a
  proxy can give). The SS and Lift-GAP runs are stack_cube_ee_100's (the same run ids,
  measured there: 0/20 held out at every snapshot). The question: the adapter fine-tuned
  from scratch on 100 first frames reads a held-out cube's x/y only to about 4 cm
  (bench/placement_probe.py, docs/results/stack_cube/); a frozen GAP adapter pre-trained
  on StackCube's scenes reads it to 2 cm, those pre-trained on Lift or PlaceSphere no
  better than scratch. Does the policy place new cubes with keypoints anchored on them?
  Settings otherwise those of stack_cube_ee_100 (seed 0, 8,000 steps, EMA snapshots at
  2k/4k/6k, the same 20 held-out episodes). One new arm (--only proxy.task=place_sphere)
  took about 85 min to its final evaluation with one worker on a 2-core CPU (shared with
  side jobs), 16 min of it collecting the 100 demos; its snapshots' evaluations add
  about 15 min more on free cores.
extends: [stack_cube_ee_curve]
base:
  data: {total_demos: 100}
axes:
  task: [stack_cube_ee]
  _arm:
    - {method: ss}
    - {method: gap}
    - {method: gap, proxy: {task: place_sphere, entities: [robot, sphere]}}
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB]}}
  num_demos: [100]
  seed: [0]
