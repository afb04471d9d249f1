"""A finished run's held-out episodes: the grid's evaluation plus any added later.

A run's ``result.json`` holds the evaluation the grid ran (``eval.episodes`` episodes from
``eval.seed`` on). ``bench/more_episodes.py`` evaluates the same final policy on the
seeds that follow and stores each batch as ``<run-id>/more_episodes/eval_s<seed>.json``
(the file ``gap-evaluate --out`` writes). This module owns that folder: where the next
batch starts, and the pooled outcomes the report reads. Added episodes never change the
run's id or its ``result.json``; the report says how many each run has.
"""

from __future__ import annotations

import json
from pathlib import Path

MORE_EPISODES_DIR = "more_episodes"

__all__ = ["MORE_EPISODES_DIR", "EpisodeError", "evaluated_episodes", "more_episode_files", "more_episodes_path",
           "next_seed", "pooled_episodes", "snapshot_step"]


class EpisodeError(ValueError):
    """An added evaluation that does not belong to its run or repeats its episodes."""


def snapshot_step(record: Path) -> int | None:
    """The training step of an EMA snapshot's evaluation record (``eval_step_<step>.json``, as
    :mod:`gap_rl.experiment` names it); None for any other record."""
    name = Path(record).name
    return int(name.removeprefix("eval_step_").removesuffix(".json")) if name.startswith("eval_step_") else None


def more_episode_files(run_dir: Path) -> list[Path]:
    folder = Path(run_dir) / MORE_EPISODES_DIR
    return sorted(folder.glob("eval_s*.json")) if folder.is_dir() else []


def more_episodes_path(run_dir: Path, first_seed: int) -> Path:
    return Path(run_dir) / MORE_EPISODES_DIR / f"eval_s{first_seed:07d}.json"


def _described(value) -> str:
    return f"a list of {len(value)}" if isinstance(value, list) else type(value).__name__


def _episodes(record: dict, where: str, seeds_required: bool = True) -> tuple[list[bool], list[int] | None]:
    success, seeds = record.get("episode_success"), record.get("seeds")
    matched = isinstance(success, list) and isinstance(seeds, list) and len(seeds) == len(success)
    if not (matched or (isinstance(success, list) and seeds is None and not seeds_required)):
        raise EpisodeError(f"{where}: expected lists 'episode_success' and 'seeds' of the same length, got "
                           f"{_described(success)} and {_described(seeds)}")
    return [bool(s) for s in success], None if seeds is None else [int(s) for s in seeds]


def _read_more(path: Path, run_id: str) -> dict:
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise EpisodeError(f"{path}: not a readable evaluation file ({e})") from e
    policy = Path(str(record.get("policy", "")))
    if (policy.parent.name, policy.name) != (run_id, "policy"):
        raise EpisodeError(f"{path}: evaluates policy {record.get('policy')!r}, expected this run's "
                           f"'{run_id}/policy'")
    return record


def evaluated_episodes(result: dict, where: str = "result.json") -> tuple[list[bool], list[int] | None]:
    """The grid's own evaluation of the run: its outcomes (``[]`` when it recorded none) and
    their env seeds (``None`` when not recorded)."""
    evaluation = (result.get("metrics") or {}).get("evaluation") or {}
    if evaluation.get("episode_success") is None:
        return [], None
    return _episodes(evaluation, f"{where} metrics.evaluation", seeds_required=False)


def pooled_episodes(result: dict, run_dir: Path) -> tuple[list[bool], list[int] | None, list[Path]]:
    """The run's episodes, the grid's first: (successes, env seeds, added files); without
    added files, :func:`evaluated_episodes`.

    Raises :class:`EpisodeError` when an added file evaluates another policy or repeats
    an episode seed, or when the run's own evaluation lacks the outcomes or seeds to pool with.
    """
    run_id = result.get("run_id") or Path(run_dir).name
    files = more_episode_files(run_dir)
    success, seeds = evaluated_episodes(result, str(Path(run_dir) / "result.json"))
    if not files:
        return success, seeds, []
    if not success or seeds is None:
        raise EpisodeError(f"{files[0]}: run {run_id}'s result.json lists no per-episode outcomes with their "
                           "env seeds, so added episodes cannot be pooled with its evaluation")
    for path in files:
        more_success, more_seeds = _episodes(_read_more(path, run_id), str(path))
        repeated = sorted(set(more_seeds) & set(seeds))
        if repeated:
            raise EpisodeError(f"{path}: episode seed {repeated[0]} is already evaluated for run {run_id}")
        success, seeds = success + more_success, seeds + more_seeds
    return success, seeds, files


def next_seed(result: dict, run_dir: Path) -> int:
    """The first env seed after every episode the run has been evaluated on."""
    _, seeds, _ = pooled_episodes(result, run_dir)
    if not seeds:
        raise EpisodeError(f"{Path(run_dir) / 'result.json'}: the run's evaluation lists no episodes")
    return max(seeds) + 1
