"""Add the task's stages to a grid's evaluation records made before the env reported them,
then report; see docs/grid.md.

  python bench/stage_eval.py --grid tool_hang_curve --workers 2
"""

import sys

from gap_rl.grid.cli import stage_eval_main

if __name__ == "__main__":
    sys.exit(stage_eval_main())
