name: stack_cube_ee_proxy
description: >
  stack_cube_ee_proxy's StackCube-scene GAP arm trained for the first 4,000 steps of the
  same 16,000-step schedule (snapshot at 2k), the budget the other arms' 4k snapshots
  had (SS and Lift-GAP: 0/20 held out there), for a session that cannot fit the 8,000-step
  run (about 35 min with one worker on a 2-core CPU once its adapter is pre-trained).
  Results go to stack_cube_ee_proxy's folder; its report lists this run beside the others.
extends: [stack_cube_ee_proxy]
base:
  train: {steps: 4000, snapshot_at: [2000]}
axes:
  task: [stack_cube_ee]
  method: [gap]
  proxy: [{task: stack_cube_ee, entities: [cubeA, cubeB]}]
  num_demos: [100]
  seed: [0]
