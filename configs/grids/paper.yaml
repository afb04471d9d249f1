name: paper
description: >
  Table I of the paper: Can, Square, Tool Hang, StackCube x {E-E, R3M+SS, DINOv2+SS,
  VC-1+SS, AFA, GAP} x {15, 20, 30, 50} demos x 3 seeds (288 runs). 1000 epochs, batch
  512, 16 keypoints per camera; GAP pre-trained for 10k steps on 100 Lift proxy demos.
  Pretrained backbone weights. Meant for GPU machines (e.g. --launcher ray).
  AFA uses the paper's best backbone per task: VC-1 on Can, R3M elsewhere.
extends: [base]
base:
  weights: pretrained
  proxy: {task: lift, num_demos: 100, steps: 10000, terms: [center, spread, div]}
  data: {image_size: 84, total_demos: 50}
  adapter: {num_keypoints: 16}
  train: {steps: null, epochs: 1000, batch_size: 512}
axes:
  task: [can, square, tool_hang, stack_cube]
  _row:
    - {method: e2e, backbone: resnet50}
    - {method: ss, backbone: r3m}
    - {method: ss, backbone: dinov2}
    - {method: ss, backbone: vc1}
    - {method: afa, backbone: vc1}
    - {method: afa, backbone: r3m}
    - {method: gap, backbone: vc1}
  num_demos: [15, 20, 30, 50]
  seed: [0, 1, 2]
exclude:
  - {method: afa, backbone: vc1, task: [square, tool_hang, stack_cube]}
  - {method: afa, backbone: r3m, task: can}
report: {paper: [main]}
