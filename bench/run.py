"""Run a grid of experiments, resumably; see docs/grid.md.

  python bench/run.py --grid default
  python bench/run.py --grid paper --dry-run
  python bench/run.py --grid default --only method=gap --only num_demos=15 --workers 2
  python bench/run.py --grid paper --launcher ray --address auto --ray-num-gpus 1
"""

import sys

from gap_rl.grid.cli import run_main

if __name__ == "__main__":
    sys.exit(run_main())
