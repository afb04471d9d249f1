# Success rates transcribed from the GAP paper, for side-by-side comparison in
# bench/report.py. Each value is [mean, std] over 3 seeds (std null where the paper
# gives none). `avg` is the paper's own Avg column.
#
# A paper value is shown beside one of our cells when our run config matches the
# table's `setting` and the row's `match` (dotted keys; a list of strings matches as a
# set, e.g. proxy.terms), and the row has a value for the task and demo count.
# The first matching row of the first listed table wins; a grid may restrict the
# tables with `report: {paper: [loss]}`.
source: "GAP paper (seed/000_29b97cd9d58ce94b), Tables I-IV; Fig. 4 and the Square-100 numbers are from the text"

defaults:
  setting: &paper_setting
    weights: pretrained
    adapter.num_keypoints: 16
    train.epochs: 1000
    train.batch_size: 512
  gap: &gap_lift
    method: gap
    backbone: vc1
    proxy.task: lift
    proxy.num_demos: 100
    proxy.steps: 10000
    proxy.terms: [center, spread, div]

tables:
  main:
    title: "Table I: multi-task evaluation (proxy LiftCube)"
    setting: *paper_setting
    rows:
      - label: "E-E (Full FT)"
        match: {method: e2e, backbone: resnet50}
        results:
          can:        {15: [0.55, 0.04], 20: [0.76, 0.02], 30: [0.88, 0.03], 50: [0.95, 0.01]}
          square:     {15: [0.15, 0.03], 20: [0.19, 0.02], 30: [0.29, 0.03], 50: [0.38, 0.02]}
          tool_hang:  {15: [0.06, 0.05], 20: [0.20, 0.10], 30: [0.13, 0.06], 50: [0.33, 0.06]}
          stack_cube: {15: [0.22, 0.10], 20: [0.23, 0.05], 30: [0.50, 0.08], 50: [0.66, 0.08]}
        avg: {can: 0.785, square: 0.253, tool_hang: 0.18, stack_cube: 0.403}
      - label: "R3M + SS"
        match: {method: ss, backbone: r3m}
        results:
          can:        {15: [0.50, 0.02], 20: [0.75, 0.05], 30: [0.78, 0.04], 50: [0.86, 0.02]}
          square:     {15: [0.12, 0.02], 20: [0.13, 0.04], 30: [0.17, 0.04], 50: [0.22, 0.02]}
          tool_hang:  {15: [0.16, 0.06], 20: [0.17, 0.06], 30: [0.27, 0.06], 50: [0.50, 0.10]}
          stack_cube: {15: [0.06, 0.01], 20: [0.09, 0.02], 30: [0.15, 0.05], 50: [0.38, 0.09]}
        avg: {can: 0.723, square: 0.158, tool_hang: 0.275, stack_cube: 0.171}
      - label: "DINOv2 + SS"
        match: {method: ss, backbone: dinov2}
        results:
          can:        {15: [0.51, 0.08], 20: [0.68, 0.03], 30: [0.73, 0.03], 50: [0.86, 0.00]}
          square:     {15: [0.10, 0.00], 20: [0.22, 0.02], 30: [0.23, 0.04], 50: [0.26, 0.03]}
          tool_hang:  {15: [0.23, 0.06], 20: [0.13, 0.06], 30: [0.20, 0.17], 50: [0.23, 0.23]}
          stack_cube: {15: [0.07, 0.01], 20: [0.10, 0.03], 30: [0.15, 0.00], 50: [0.60, 0.05]}
        avg: {can: 0.695, square: 0.203, tool_hang: 0.198, stack_cube: 0.230}
      - label: "VC-1 + SS"
        match: {method: ss, backbone: vc1}
        results:
          can:        {15: [0.49, 0.06], 20: [0.64, 0.10], 30: [0.82, 0.05], 50: [0.89, 0.02]}
          square:     {15: [0.07, 0.06], 20: [0.24, 0.06], 30: [0.23, 0.03], 50: [0.32, 0.05]}
          tool_hang:  {15: [0.20, 0.05], 20: [0.17, 0.11], 30: [0.20, 0.10], 50: [0.43, 0.05]}
          stack_cube: {15: [0.04, 0.01], 20: [0.08, 0.05], 30: [0.28, 0.02], 50: [0.63, 0.03]}
        avg: {can: 0.710, square: 0.215, tool_hang: 0.250, stack_cube: 0.258}
      # AFA: "the best performing VFM ... for AFA is VC1 for Can and R3M for the other tasks"
      - label: "AFA"
        match: {method: afa, backbone: vc1}
        results:
          can:        {15: [0.46, 0.01], 20: [0.74, 0.02], 30: [0.78, 0.02], 50: [0.93, 0.05]}
        avg: {can: 0.728}
      - label: "AFA"
        match: {method: afa, backbone: r3m}
        results:
          square:     {15: [0.15, 0.02], 20: [0.19, 0.03], 30: [0.32, 0.04], 50: [0.43, 0.04]}
          tool_hang:  {15: [0.20, 0.10], 20: [0.23, 0.10], 30: [0.30, 0.06], 50: [0.45, 0.10]}
          stack_cube: {15: [0.09, 0.02], 20: [0.14, 0.03], 30: [0.25, 0.02], 50: [0.44, 0.08]}
        avg: {square: 0.273, tool_hang: 0.295, stack_cube: 0.230}
      - label: "GAP (Ours)"
        match: *gap_lift
        results:
          can:        {15: [0.62, 0.06], 20: [0.80, 0.02], 30: [0.94, 0.04], 50: [0.96, 0.02]}
          square:     {15: [0.20, 0.03], 20: [0.33, 0.03], 30: [0.37, 0.01], 50: [0.53, 0.03]}
          tool_hang:  {15: [0.27, 0.06], 20: [0.33, 0.06], 30: [0.37, 0.06], 50: [0.63, 0.05]}
          stack_cube: {15: [0.20, 0.03], 20: [0.24, 0.04], 30: [0.61, 0.10], 50: [0.80, 0.02]}
        avg: {can: 0.830, square: 0.358, tool_hang: 0.400, stack_cube: 0.463}

  square_100:
    title: "Square with 100 demos (Sec. IV-B text)"
    setting: *paper_setting
    rows:
      - label: "VC-1 + SS"
        match: {method: ss, backbone: vc1}
        results: {square: {100: [0.64, 0.05]}}
      - label: "VC-1 + AFA"
        match: {method: afa, backbone: vc1}
        results: {square: {100: [0.65, 0.03]}}
      - label: "GAP (Ours)"
        match: *gap_lift
        results: {square: {100: [0.68, 0.02]}}

  proxy:
    title: "Table II: proxy task ablation (StackCube)"
    setting: *paper_setting
    rows:
      - label: "ResNet50 E-E"
        match: {method: e2e, backbone: resnet50}
        results: {stack_cube: {15: [0.22, 0.10], 20: [0.23, 0.05], 30: [0.50, 0.08], 50: [0.66, 0.08]}}
      - label: "VC-1 + SS (no pre-training)"
        match: {method: ss, backbone: vc1}
        results: {stack_cube: {15: [0.04, 0.01], 20: [0.08, 0.05], 30: [0.28, 0.02], 50: [0.63, 0.03]}}
      - label: "AFA"
        match: {method: afa, backbone: r3m}
        results: {stack_cube: {15: [0.09, 0.02], 20: [0.14, 0.03], 30: [0.25, 0.02], 50: [0.44, 0.08]}}
      - label: "GAP (Same Table)"
        match: {method: gap, backbone: vc1, proxy.task: place_sphere}
        results: {stack_cube: {15: [0.36, 0.07], 20: [0.35, 0.06], 30: [0.56, 0.10], 50: [0.80, 0.01]}}
      - label: "GAP (Cross Table)"
        match: {method: gap, backbone: vc1, proxy.task: place_sphere_white}
        results: {stack_cube: {15: [0.28, 0.15], 20: [0.31, 0.06], 30: [0.54, 0.10], 50: [0.74, 0.02]}}
      - label: "GAP (Cross-Sim)"
        match: {method: gap, backbone: vc1, proxy.task: lift}
        results: {stack_cube: {15: [0.19, 0.06], 20: [0.24, 0.04], 30: [0.61, 0.10], 50: [0.80, 0.02]}}

  loss:
    title: "Table III: GAP loss ablation (Square, 30 demos; no std given)"
    setting: *paper_setting
    rows:
      - {label: "cen+div+spr", match: {method: gap, backbone: vc1, proxy.terms: [center, div, spread]}, results: {square: {30: [0.37, null]}}}
      - {label: "cen+div",     match: {method: gap, backbone: vc1, proxy.terms: [center, div]},         results: {square: {30: [0.24, null]}}}
      - {label: "cen+spr",     match: {method: gap, backbone: vc1, proxy.terms: [center, spread]},      results: {square: {30: [0.32, null]}}}
      - {label: "div+spr",     match: {method: gap, backbone: vc1, proxy.terms: [div, spread]},         results: {square: {30: [0.26, null]}}}
      - {label: "cen",         match: {method: gap, backbone: vc1, proxy.terms: [center]},              results: {square: {30: [0.30, null]}}}
      - {label: "spr",         match: {method: gap, backbone: vc1, proxy.terms: [spread]},              results: {square: {30: [0.26, null]}}}
      - {label: "div",         match: {method: gap, backbone: vc1, proxy.terms: [div]},                 results: {square: {30: [0.22, null]}}}

  pretrain:
    title: "Table IV: pretraining objective (Square, 30 demos)"
    setting: *paper_setting
    rows:
      - {label: "VC-1 + SS, no pretraining",     match: {method: ss, backbone: vc1},                          results: {square: {30: [0.23, 0.03]}}}
      - {label: "VC-1 + SS + policy training",   match: {method: policy_pretrain, backbone: vc1, adapter.pooler: ss},  results: {square: {30: [0.19, 0.04]}}}
      - {label: "VC-1 + AFA, no pretraining",    match: {method: afa, backbone: vc1},                         results: {square: {30: [0.31, 0.05]}}}
      - {label: "VC-1 + AFA + policy training",  match: {method: policy_pretrain, backbone: vc1, adapter.pooler: afa}, results: {square: {30: [0.27, 0.05]}}}
      - {label: "VC-1 + SS + GAP",               match: *gap_lift,                                            results: {square: {30: [0.37, 0.06]}}}

  backbone:
    title: "Fig. 4: poolers x backbones (Square, 30 demos); only the values quoted in the text"
    setting: *paper_setting
    rows:
      - {label: "DINOv2 + SS",  match: {method: ss, backbone: dinov2},  results: {square: {30: [0.23, null]}}}
      - {label: "DINOv2 + AFA", match: {method: afa, backbone: dinov2}, results: {square: {30: [0.19, null]}}}
      - {label: "DINOv2 + GAP", match: {method: gap, backbone: dinov2}, results: {square: {30: [0.29, null]}}}
      - {label: "VC-1 + GAP",   match: {method: gap, backbone: vc1},    results: {square: {30: [0.37, null]}}}
      - {label: "E-E",          match: {method: e2e, backbone: resnet50}, results: {square: {30: [0.29, null]}}}
