name: pretrain_ablation
description: >
  Table IV: Square, 30 demos. VC-1 + SS and VC-1 + AFA without pre-training, the same
  adapters pre-trained with the action (diffusion) loss on the 100 Lift proxy demos
  (method policy_pretrain; only backbone + adapter are transferred), and GAP; 3 seeds.
extends: [paper]
base:
  task: square
  num_demos: 30
axes:
  _row:
    - {method: ss, backbone: vc1}
    - {method: policy_pretrain, backbone: vc1, adapter: {pooler: ss}}
    - {method: afa, backbone: vc1}
    - {method: policy_pretrain, backbone: vc1, adapter: {pooler: afa}}
    - {method: gap, backbone: vc1}
  seed: [0, 1, 2]
report: {paper: [pretrain]}
