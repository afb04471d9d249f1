name: backbone_ablation
description: >
  Fig. 4: every pooler (global average pooling, spatial softmax, AFA, GAP) on every
  frozen backbone (R3M, DINOv2, VC-1), Square and StackCube with 30 demos, 3 seeds,
  plus the ResNet-50 E-E reference (78 runs).
extends: [paper]
base:
  num_demos: 30
axes:
  task: [square, stack_cube]
  backbone: [r3m, dinov2, vc1]
  method: [avgpool, ss, afa, gap]
  seed: [0, 1, 2]
include:
  - method: e2e
    backbone: resnet50
    axes: {task: [square, stack_cube], seed: [0, 1, 2]}
report: {paper: [backbone, main]}
