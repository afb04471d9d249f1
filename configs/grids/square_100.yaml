name: square_100
description: >
  Square with 100 demonstrations (Sec. IV-B): VC-1 + SS, VC-1 + AFA and GAP, 3 seeds.
  Paper: 0.64 (0.05), 0.65 (0.03), 0.68 (0.02).
extends: [paper]
base:
  task: square
  num_demos: 100
  data: {total_demos: 100}
axes:
  _row:
    - {method: ss, backbone: vc1}
    - {method: afa, backbone: vc1}
    - {method: gap, backbone: vc1}
  seed: [0, 1, 2]
report: {paper: [square_100]}
