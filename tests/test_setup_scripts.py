"""The set-up scripts the Quickstart commands run before anything is installed."""

import subprocess
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _check_disk(path, gib):
    return subprocess.run(["bash", str(SCRIPTS / "check_disk_space.sh"), str(path), str(gib)],
                          capture_output=True, text=True)


def test_disk_check_refuses_a_disk_too_small_naming_the_folder_and_the_sizes(tmp_path):
    venv = tmp_path / "not" / "yet" / ".venv"  # checked on the nearest folder that exists
    out = _check_disk(venv, 10**9)
    assert out.returncode == 1
    assert str(tmp_path) in out.stderr and "1000000000 GiB" in out.stderr and "GiB are free" in out.stderr


def test_disk_check_passes_when_there_is_room(tmp_path):
    out = _check_disk(tmp_path / ".venv", 0)
    assert out.returncode == 0 and out.stderr == ""
