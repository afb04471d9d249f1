name: proxy_ablation
description: >
  Table II: StackCube with GAP pre-trained on PlaceSphere (same table), PlaceSphere on a
  white table (cross table) and Lift (cross simulator), next to E-E, VC-1 + SS and AFA
  (R3M); 15/20/30/50 demos, 3 seeds (72 runs). K=16 does not split over PlaceSphere's
  three entities, so its GAP groups supervise the robot and the sphere (8 keypoints each).
extends: [paper]
base:
  task: stack_cube
axes:
  _row:
    - {method: e2e, backbone: resnet50}
    - {method: ss, backbone: vc1}
    - {method: afa, backbone: r3m}
    - {method: gap, backbone: vc1, proxy: {task: place_sphere, entities: [robot, sphere]}}
    - {method: gap, backbone: vc1, proxy: {task: place_sphere_white, entities: [robot, sphere]}}
    - {method: gap, backbone: vc1, proxy: {task: lift}}
  num_demos: [15, 20, 30, 50]
  seed: [0, 1, 2]
report: {paper: [proxy]}
