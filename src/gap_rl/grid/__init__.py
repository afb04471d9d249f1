"""Experiment grids: expand grid files into runs, execute them resumably, report.

``spec`` (grid files, run ids), ``runner`` (plan + execution), ``launchers`` (local
processes, Ray), ``plumbing`` (a grid's runs at toy sizes), ``report`` (paper-layout tables and plots), ``cli`` (bench/*.py).
Importing this package does not import torch or the experiment code.
"""

from gap_rl.grid.api import ExperimentAPI, real_api
from gap_rl.grid.spec import Grid, GridError, Run, expand_grid, load_grid, run_id

__all__ = ["ExperimentAPI", "Grid", "GridError", "Run", "expand_grid", "load_grid", "real_api", "run_id"]
