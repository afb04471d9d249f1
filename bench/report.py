"""Tables (Markdown, CSV, LaTeX) and plots from a grid's results; see docs/grid.md.

  python bench/report.py results/default
"""

import sys

from gap_rl.grid.cli import report_main

if __name__ == "__main__":
    sys.exit(report_main())
