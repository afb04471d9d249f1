"""Success-rate statistics for the report: intervals on pooled episodes and a
two-level bootstrap of a difference between two methods.

A run's outcome is a list of per-episode successes; a method's result in one grid
cell is the list of its runs (one per seed). Seeds differ in training, episodes in
the initial state, so the difference's interval resamples both: seeds with
replacement, then episodes with replacement within each drawn seed.

When both methods were trained with the same seeds and evaluated on the same seeded
episodes (the grid's default), the difference is *paired*: one draw of seeds and one
draw of episodes serve both methods, so what every method finds hard (an episode's
initial state, a seed's data order) cancels instead of widening the interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default)."""
    if n <= 0:
        raise ValueError(f"wilson_interval: need at least one episode, got n={n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes={successes} outside [0, {n}]")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _bootstrap_rates(runs: Sequence[Sequence[bool]], draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` bootstrap replicates of the pooled success rate of ``runs``."""
    arrays = [np.asarray(r, dtype=float) for r in runs]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("bootstrap: every run needs at least one episode")
    seeds = rng.integers(0, len(arrays), size=(draws, len(arrays)))
    totals = np.zeros(draws)
    counts = np.zeros(draws)
    for i, a in enumerate(arrays):
        # for each draw, how many times run i was drawn, each time with resampled episodes
        times = (seeds == i).sum(axis=1)
        for k in range(1, int(times.max(initial=0)) + 1):
            rows = times >= k
            picks = rng.integers(0, a.size, size=(int(rows.sum()), a.size))
            totals[rows] += a[picks].sum(axis=1)
            counts[rows] += a.size
    return totals / counts


def _paired_differences(runs_a, runs_b, draws: int, rng: np.random.Generator) -> np.ndarray:
    """Replicates of the pooled difference with shared draws: ``runs_a[i][j]`` and
    ``runs_b[i][j]`` are the same training seed ``i`` and the same episode ``j``.

    Seeds may hold different numbers of episodes (one topped up with more held-out episodes
    than another): episode ``j`` is the same episode in every seed that has it, one draw of
    episode positions serves every drawn seed, and each draw pools the (seed, episode) pairs
    that exist. A draw in which none exists gives NaN (ignored by the quantiles)."""
    lengths = [len(r) for r in runs_a]
    if not lengths or lengths != [len(r) for r in runs_b] or min(lengths) == 0:
        raise ValueError(f"paired bootstrap: both methods need the same episodes per seed, got "
                         f"{lengths} and {[len(r) for r in runs_b]}")
    seeds, episodes = len(lengths), max(lengths)
    d, have = np.zeros((seeds, episodes)), np.zeros((seeds, episodes))
    for i, (x, y) in enumerate(zip(runs_a, runs_b)):
        d[i, :len(x)] = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
        have[i, :len(x)] = 1.0
    diff = np.empty(draws)
    for start in range(0, draws, 1000):  # chunks keep the [draws, seeds, episodes] index small
        n = min(1000, draws - start)
        s = rng.integers(0, seeds, size=(n, seeds, 1))
        e = rng.integers(0, episodes, size=(n, 1, episodes))
        counts = have[s, e].sum(axis=(1, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            diff[start:start + n] = d[s, e].sum(axis=(1, 2)) / counts
    return diff


def bootstrap_difference(runs_a: Sequence[Sequence[bool]], runs_b: Sequence[Sequence[bool]], *,
                         paired: bool = False, draws: int = 10_000, seed: int = 0, level: float = 0.95) -> dict:
    """Pooled success of ``a`` minus that of ``b`` with a percentile bootstrap interval.

    ``paired``: run ``i`` of both lists shares its training seed and its episodes' seeds
    (see the module docstring); otherwise the two methods are resampled independently.
    """
    rng = np.random.default_rng(seed)
    if paired:
        diff = _paired_differences(runs_a, runs_b, draws, rng)
        method = ("paired percentile bootstrap: the same training seeds and evaluation episodes for both "
                  "methods; seeds, then episodes, resampled with replacement, one draw for both methods")
    else:
        diff = _bootstrap_rates(runs_a, draws, rng) - _bootstrap_rates(runs_b, draws, rng)
        method = "percentile bootstrap: seeds resampled with replacement, then episodes within each seed"
    observed = (sum(map(sum, runs_a)) / sum(map(len, runs_a))) - (sum(map(sum, runs_b)) / sum(map(len, runs_b)))
    tail = (1 - level) / 2
    lo, hi = np.nanquantile(diff, [tail, 1 - tail])
    return {"difference": float(observed), "low": float(lo), "high": float(hi), "level": level, "draws": draws,
            "paired": paired, "method": method}
