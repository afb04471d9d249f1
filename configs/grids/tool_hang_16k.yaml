name: tool_hang_16k
description: >
  tool_hang_curve's two runs (GAP with the default grid's Lift adapter, and SS; seed 0,
  30 scripted demos) trained through the whole 16,000-step schedule instead of its first
  8,000 (70 epochs of the 14,777 demo frames instead of 35), with EMA snapshots at 4k, 8k
  and 12k evaluated on the same 20 held-out episodes. The question: at 8k both arms hung
  the tool 0/20, so success could not compare them; the evaluation now records each
  episode's Tool Hang stages (frame grasped, upright, inserted; tool grasped, hung), so
  does either arm get further along the task with twice the training, and does one get
  further than the other? The 4k and 8k snapshots are the same points of the same
  schedule as tool_hang_curve's 4k snapshot and final policy (a check of the snapshots).
  About 110 min of training per run with two workers on a 2-core CPU, plus about 11 min
  per evaluation; runs resume from their checkpoints (every 1,000 steps).
extends: [tool_hang_curve]
base:
  train: {steps: 16000, snapshot_at: [4000, 8000, 12000]}
axes:
  task: [tool_hang]
  method: [gap, ss]
  num_demos: [30]
  seed: [0]
