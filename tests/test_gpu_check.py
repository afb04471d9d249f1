"""The prepared GPU check starts on a CPU-only machine (as a dry run), and bad devices stop the grid."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_dry_run_plans_the_smoke_grid_on_cuda(tmp_path):
    env = {**os.environ, "PYTHON": sys.executable}
    out = subprocess.run(["bash", str(ROOT / "bench" / "gpu_check.sh"), "--dry-run", "--results", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "bench/run.py --grid smoke --device cuda" in out.stdout
    assert "[gap_adapter]" in out.stdout  # validated and planned by the real experiment API
    assert out.stdout.count("[pending] can-") == 2


def test_a_bad_device_stops_the_grid_naming_it(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--grid", "smoke", "--dry-run",
                          "--device", "gpu", "--results-root", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2
    assert "device 'gpu': expected 'auto', 'cpu', 'cuda' or 'cuda:N'" in out.stderr
