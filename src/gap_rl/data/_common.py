"""Shared pieces of the demo readers and writer: what a file's episodes are, error types,
demo-count selection and the finite-number check. Light (NumPy only): the run config
imports it."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = [
    "FRAME_SOURCES",
    "DemoDataError",
    "DemoFileBusyError",
    "DemoKeyError",
    "check_finite",
    "select_names",
    "sort_numbered",
]

# What a file's episodes are: "demos", the scripted expert's successful episodes; "resets",
# one reset frame per seed and no expert (:mod:`gap_rl.envs.experts.scenes`), for GAP only.
FRAME_SOURCES = ("demos", "resets")


class DemoDataError(ValueError):
    """A demonstration file cannot be used as asked.

    The message always names the file and, where one is involved, the key or demo
    and what was expected. ``path`` and ``key`` are also kept as attributes.
    """

    def __init__(self, path, message: str, key: str | None = None):
        self.path = str(path)
        self.key = key
        where = f"{self.path}" + (f" [{key}]" if key else "")
        super().__init__(f"{where}: {message}")

    def __str__(self) -> str:  # keep KeyError subclasses from quoting the text
        return self.args[0]


class DemoFileBusyError(DemoDataError):
    """Another process holds the file's HDF5 lock (it is being written): not corruption."""


class DemoKeyError(DemoDataError, KeyError):
    """A key (group, dataset or demo) the reader needs is absent from the file."""


def check_finite(array, path, key: str, what: str = "the dataset") -> None:
    """Refuse NaN or Inf in a float ``array`` [T, ...] with :class:`DemoDataError`.

    The message names ``path``, ``key`` (a dataset path such as
    ``data/demo_3/actions``, which also names the demo), the first bad index (C order,
    so the earliest step) and how many entries are bad. Non-float arrays pass.
    One NaN action would otherwise pass silently into the min-max normaliser and
    turn every normalised action of the run into NaN.
    """
    a = np.asarray(array)
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.complexfloating)):
        return
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    value = a[first] if first else a[()]
    kind = "NaN" if np.isnan(value) else ("+Inf" if np.real(value) > 0 else "-Inf")
    step = f"step {first[0]}, " if first else ""
    raise DemoDataError(
        path,
        f"{what} holds {kind} at index {list(first)} ({step}first of {int(bad.sum())} non-finite "
        f"value(s) in {a.size}); actions, observations and states must be finite numbers",
        key=key,
    )


def sort_numbered(names: Sequence[str], prefix: str) -> list[str]:
    """Names of the form ``<prefix><int>``, sorted by the integer (demo_2 < demo_10)."""
    keep = []
    for name in names:
        if name.startswith(prefix) and name[len(prefix):].isdigit():
            keep.append(name)
    return sorted(keep, key=lambda n: int(n[len(prefix):]))


def select_names(
    names: Sequence[str],
    num_demos: int | None,
    select: str,
    seed: int,
    path: str | Path,
) -> list[str]:
    """Pick ``num_demos`` of ``names`` (already in file order).

    ``select="first"`` takes the first N in file order; ``select="random"`` draws N
    distinct ones with ``numpy.random.default_rng(seed)`` and returns them in file
    order, so the same (file, N, seed) always gives the same demos. ``None`` takes all.
    """
    names = list(names)
    if not names:
        raise DemoDataError(path, "the file holds no demonstrations", key="data")
    if select not in ("first", "random"):
        raise ValueError(f"select must be 'first' or 'random', got {select!r}")
    if num_demos is None:
        return names
    num_demos = int(num_demos)
    if num_demos <= 0:
        raise ValueError(f"num_demos must be positive, got {num_demos}")
    if num_demos > len(names):
        raise DemoDataError(
            path,
            f"asked for {num_demos} demonstrations but the file holds only {len(names)}",
            key="data",
        )
    if select == "first":
        return names[:num_demos]
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(names), size=num_demos, replace=False)
    return [names[i] for i in sorted(chosen.tolist())]
