"""A child process that ends when the process that started it ends.

A grid killed with SIGTERM or SIGKILL runs no clean-up code: its pool workers would go
on training their runs, and the evaluation subprocesses it started would go on holding
a core, while a rerun of the grid trains and evaluates into the same folders.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["end_with_parent"]


def end_with_parent(parent: int) -> bool:
    """Ask Linux to send this process SIGTERM when its parent dies (``prctl``
    ``PR_SET_PDEATHSIG``), and end it now if its parent is no longer ``parent`` (the
    parent died before the call). False where the signal is not available.

    Linux sends the signal when the *thread* that started this process ends, so the
    parent must start it from a thread that outlives it (the main thread, or a thread
    that waits for it, as :func:`subprocess.run` does)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes  # noqa: PLC0415

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(1, signal.SIGTERM, 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False
    if armed and os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)
    return armed
