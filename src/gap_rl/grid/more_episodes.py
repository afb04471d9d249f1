"""More held-out episodes for a grid's finished runs (``bench/more_episodes.py``).

An interval over 20 episodes of one policy is about +-0.2 wide; evaluating the same
final policies on more seeds is the cheapest way to narrow it. ``--total N`` tops every
finished run up to ``N`` episodes in all, so a rerun after an interruption (or with the
same ``N``) only does what is missing. The files land in each run's
``more_episodes/`` folder (:mod:`gap_rl.grid.episodes`) and the report pools them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from gap_rl.grid.api import lazy_evaluate_more_episodes
from gap_rl.grid.episodes import pooled_episodes
from gap_rl.grid.launchers import run_all
from gap_rl.grid.runner import run_status
from gap_rl.grid.spec import Run

__all__ = ["plan_more_episodes", "add_episodes"]


def plan_more_episodes(runs: list[Run], results_dir: Path, total: int) -> tuple[list[tuple[Run, int]], list[str]]:
    """``([(run, episodes to add)], [ids of runs not finished])``; runs that already
    have ``total`` episodes or more appear in neither."""
    if total < 1:
        raise ValueError(f"--total: expected a positive episode count, got {total}")
    todo, unfinished = [], []
    for run in runs:
        if run_status(run, results_dir) != "done":
            unfinished.append(run.id)
            continue
        run_dir = results_dir / run.id
        success, _, _ = pooled_episodes(json.loads((run_dir / "result.json").read_text()), run_dir)
        if len(success) < total:
            todo.append((run, total - len(success)))
    return todo, unfinished


def _evaluate_task(evaluate: Callable, cfg: dict, run_dir: str, episodes: int) -> dict:
    """One run's evaluation, as a launcher task: a failure is reported, not raised, so
    that the other runs go on."""
    try:
        return {"run_dir": run_dir, "status": "ok", "file": str(evaluate(cfg, Path(run_dir), episodes))}
    except Exception as e:  # noqa: BLE001 - recorded and printed by the caller
        return {"run_dir": run_dir, "status": "failed", "error": f"{type(e).__name__}: {e}"}


def add_episodes(todo: list[tuple[Run, int]], results_dir: Path, launcher,
                 evaluate: Callable = lazy_evaluate_more_episodes, progress: bool = True) -> list[dict]:
    """Run ``todo`` (from :func:`plan_more_episodes`) on ``launcher``, then close it; one
    record per run.

    ``evaluate(cfg, run_dir, episodes) -> file`` must be picklable for a process launcher.
    """
    calls = [(run.id, (evaluate, run.config, str(results_dir / run.id), episodes)) for run, episodes in todo]
    done = run_all(calls, _evaluate_task, launcher, desc="more episodes", progress=progress)
    return [{"run_id": run_id, **out} for run_id, out in done]
