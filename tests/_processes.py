"""Test helpers for processes that must end with the process that started them."""

import os
import signal
import subprocess
import time
from pathlib import Path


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


def assert_child_ends_with_its_killed_parent(parent: subprocess.Popen, pid_file: Path) -> None:
    """Wait for ``parent``'s child to write its pid to ``pid_file``, SIGKILL ``parent`` (so
    none of its clean-up code runs), and assert the child ends too."""
    child = None
    try:
        assert _wait_for(pid_file.is_file, 120), "the child never started"
        child = int(pid_file.read_text())
        assert _alive(child)
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        assert _wait_for(lambda: not _alive(child), 30), "the child outlived its parent"
    finally:
        parent.kill()
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)
