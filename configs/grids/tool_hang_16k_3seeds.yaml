name: tool_hang_16k  # the same results folder: seed 0's gap and ss runs are reused
description: >
  tool_hang_16k with training seeds 1 and 2 added: GAP (the default grid's Lift adapter) vs
  SS on Tool Hang, 30 demos, the whole 16,000-step schedule with EMA snapshots at 4k, 8k and
  12k on the same 20 held-out episodes, each episode's stages recorded. Seed 0 gave 0/20
  for both arms at every point, and stages ahead or level for SS throughout (16k: tool
  grasped GAP 10/20, SS 15/20; frame inserted 2/20 and 3/20; docs/results/tool_hang/):
  does SS's lead hold over three training seeds (60 episodes a point and arm)? The seed
  axis comes first so that the pairs run seed by seed: about 2 h 10 min a pair with two
  workers on a 2-core CPU machine (training about 110 min, four evaluations of about
  10 min each, the snapshots' beside the training); a run cut off mid-schedule keeps its
  snapshots' evaluations and resumes from its last checkpoint.
extends: [tool_hang_16k]
axes:
  task: [tool_hang]
  num_demos: [30]
  seed: [0, 1, 2]
  method: [gap, ss]
