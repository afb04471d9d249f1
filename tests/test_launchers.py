"""Grid launchers: a pool's workers end with the grid process."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

TASK = '''
import os, time

def write_pid_and_wait(path):
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(path + ".tmp", path)
    time.sleep(600)
'''


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in state  # a zombie has ended, only not yet been reaped


def _wait_for(predicate, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_killed_grid_takes_its_workers_with_it(tmp_path):
    (tmp_path / "task_mod.py").write_text(TASK)
    pid_file = tmp_path / "worker.pid"
    grid = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(tmp_path)!r})
        from gap_rl.grid.launchers import ProcessLauncher
        from task_mod import write_pid_and_wait
        launcher = ProcessLauncher(1)
        launcher.submit(write_pid_and_wait, {str(pid_file)!r})
        time.sleep(600)
    """)])
    worker = None
    try:
        assert _wait_for(pid_file.is_file, 120), "the worker never started"
        worker = int(pid_file.read_text())
        assert _alive(worker)
        grid.send_signal(signal.SIGKILL)  # no clean-up code of the grid runs
        grid.wait(30)
        assert _wait_for(lambda: not _alive(worker), 30), "the worker outlived the grid"
    finally:
        grid.kill()
        if worker is not None and _alive(worker):
            os.kill(worker, signal.SIGKILL)
