"""Evaluate a grid's finished runs on more held-out episodes, then report; see docs/grid.md.

  python bench/more_episodes.py --grid stack_cube_ee_scenes_3seeds --total 60 --workers 2
"""

import sys

from gap_rl.grid.cli import more_episodes_main

if __name__ == "__main__":
    sys.exit(more_episodes_main())
