"""Holding Ctrl-C back while a demo is written, so a file never ends on half a demo."""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["hold_interrupts"]


@contextlib.contextmanager
def hold_interrupts():
    """Delay SIGINT until the block is done (main thread only; a no-op elsewhere).

    A SIGINT that arrived inside the block is delivered on exit: to the handler that
    was installed before (``KeyboardInterrupt`` for Python's default one).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []

    def _remember(signum, frame):
        pending.append(signum)

    try:
        previous = signal.signal(signal.SIGINT, _remember)
    except (ValueError, OSError):  # e.g. embedded interpreters
        yield
        return
    try:
        yield
    finally:
        # None: the old handler was not installed from Python; the default is the closest
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
        if pending and previous is not signal.SIG_IGN:
            if callable(previous):
                previous(signal.SIGINT, None)
            else:
                raise KeyboardInterrupt
