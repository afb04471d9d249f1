"""Copy a grid's finished runs' records, without weights, to a folder to commit; see docs/grid.md.

  python bench/export_runs.py --grid stack_cube_ee_scenes_50demos --only num_demos=50 \
      --to docs/results/stack_cube/scenes_50demos/runs
"""

import sys

from gap_rl.grid.cli import export_runs_main

if __name__ == "__main__":
    sys.exit(export_runs_main())
