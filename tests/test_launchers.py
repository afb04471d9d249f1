"""Grid launchers: a pool's workers end with the grid process."""

import subprocess
import sys
import textwrap

import pytest

from _processes import assert_child_ends_with_its_killed_parent

TASK = '''
import os, time

def write_pid_and_wait(path):
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(path + ".tmp", path)
    time.sleep(600)
'''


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
    assert_child_ends_with_its_killed_parent(grid, pid_file)
