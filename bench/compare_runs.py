"""Check that two runs agree where they overlap (demos, initial adapter, training loss,
per-episode evaluations at shared steps); see docs/grid.md.

  python bench/compare_runs.py docs/results/tool_hang/runs/tool_hang-ss-efficientnet_lite0-n30-s0-b799a226 \
      docs/results/tool_hang/runs_16k/tool_hang-ss-efficientnet_lite0-n30-s0-fe747d0a
"""

import sys

from gap_rl.grid.cli import compare_runs_main

if __name__ == "__main__":
    sys.exit(compare_runs_main())
