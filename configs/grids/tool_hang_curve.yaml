name: tool_hang_curve
description: >
  The curve grid on robosuite Tool Hang (ToolHang, the paper's long-horizon Table I task;
  700-step episodes), for GAP and ss: one 8,000-step run per method (seed 0) on the first
  half of the 16,000-step schedule, EMA snapshots at 2k, 4k and 6k steps evaluated on the
  same 20 held-out episodes as the final policy; 30 scripted demos (the scripted expert
  hangs the tool 20/20, docs/envs.md), GAP's adapter the default grid's, pre-trained on
  Lift. The question, as square_curve's: which budget a Tool Hang comparison needs on a
  2-core CPU, before any seeds are spent on it. Everything else is the default grid's
  (Lite0 pretrained and frozen, 84 px frames; robomimic's Tool Hang images are 240 px,
  and the frame's post and the wrench's hole are a few pixels wide at 84).
extends: [curve]
axes:
  task: [tool_hang]
  method: [gap, ss]
  num_demos: [30]
  seed: [0]
