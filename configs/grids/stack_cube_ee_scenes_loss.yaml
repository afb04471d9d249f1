name: stack_cube_ee_scenes_loss
description: >
  Table III's question (is every GAP loss term needed?) where this machine has a GAP effect:
  StackCube, 100 stack_cube_ee demos, GAP anchored on 2,000 StackCube reset scenes and then
  fine-tuned, pre-trained once without the diversity term (center, spread) and once without
  the spread term (center, div), next to the full loss. With all three terms, over seeds
  0-2 x 60 held-out episodes (ImageNet EfficientNet-Lite0, pretrained, frozen; 8k steps)
  GAP stacked 29/180 = 0.16 [0.11, 0.22] and SS 5/180 = 0.03 [0.01, 0.06]. The paper
  (Square, 30 demos) loses success without either term: without div the keypoints collapse
  onto the mask centroids, without spread they cluster. The full-loss runs are
  stack_cube_ee_scenes' own (copy their run records from docs/results/stack_cube/scenes/runs/
  into this results folder: the same config hashes, skipped as done), so each seed adds two
  8,000-step trainings (30-80 minutes each on one core beside another), then
  `bench/more_episodes.py --total 60`. Each ablated adapter is pre-trained once (a few
  minutes) and shared by the seeds.
extends: [stack_cube_ee_scenes_5seeds]
axes:
  task: [stack_cube_ee]
  seed: [0, 1, 2, 3, 4]
  _arm:
    - {method: gap, proxy: {task: stack_cube_ee, entities: [cubeA, cubeB], frames: resets, num_demos: 2000}}
  proxy.terms:
    - [center, spread, div]
    - [center, spread]
    - [center, div]
  num_demos: [100]
