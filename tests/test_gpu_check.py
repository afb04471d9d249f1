"""The prepared GPU check: its dry run on a CPU-only machine, bad devices stopping the grid, the device bundle's checks."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_dry_run_plans_the_smoke_grid_and_the_table_i_cell_on_cuda(tmp_path):
    env = {**os.environ, "PYTHON": sys.executable}
    out = subprocess.run(["bash", str(ROOT / "bench" / "gpu_check.sh"), "--dry-run", "--results", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "bench/run.py --grid smoke --device cuda" in out.stdout
    assert "[gap_adapter]" in out.stdout  # validated and planned by the real experiment API
    assert out.stdout.count("[pending] can-") == 3
    assert "bench/run.py --grid gpu_cell --device cuda --workers 4" in out.stdout
    assert "[pending] can-gap-efficientnet_lite0-n15-s0-" in out.stdout  # Table I: Can, GAP, 15 demos, seed 0


def test_a_bad_device_stops_the_grid_naming_it(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--grid", "smoke", "--dry-run",
                          "--device", "gpu", "--results-root", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2
    assert "device 'gpu': expected 'auto', 'cpu', 'cuda' or 'cuda:N'" in out.stderr


def _bundle(tmp_path, packages, site_bytes=1000):
    import importlib.util

    spec = importlib.util.spec_from_file_location("device_bundle", ROOT / "bench" / "device_bundle.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    carry = tmp_path / "carry"
    carry.mkdir(parents=True)
    (carry / "manifest.json").write_text(json.dumps({"packages": packages, "gl_debs": ["libegl1.deb"]}))
    with open(carry / "site.tar.xz", "wb") as f:
        f.truncate(site_bytes)  # sparse: its size is what counts
    return mod


def test_device_bundle_check_refuses_stale_versions_and_a_bundle_over_the_limit(tmp_path, capsys):
    import importlib.metadata as md

    torch_version = md.version("torch")
    mod = _bundle(tmp_path / "ok", {"torch": torch_version})
    assert mod.check(tmp_path / "ok") == 0
    assert f"torch=={torch_version}" in capsys.readouterr().out
    mod = _bundle(tmp_path / "stale", {"torch": "0.0.1"})
    assert mod.check(tmp_path / "stale") == 1
    assert "built for other versions than installed here" in capsys.readouterr().err
    mod = _bundle(tmp_path / "big", {"torch": torch_version}, site_bytes=mod.CARRY_LIMIT_BYTES)
    assert mod.check(tmp_path / "big") == 1  # with the working tree on top it is over
    assert "over the device tool's 64 MiB limit" in capsys.readouterr().err
    assert mod.check(tmp_path / "none") == 1
