"""Stages for evaluations recorded before the env reported them (``bench/stage_eval.py``).

An evaluation is repeatable: the same policy on the same seeds runs the same episodes.
Each evaluation record of a finished run that lacks ``stage_counts`` (``eval.json``,
``eval_step_<step>.json``, ``more_episodes/eval_s<seed>.json``) is run again with the
run's evaluation settings on its own seeds, into ``<run>/stage_reruns/``. When every
episode's success and length are the ones recorded, the record gains the rerun's
stages (``stage_names``, ``episode_stages``, ``stage_counts``, and ``stages_rerun``
saying where they came from) and the rerun file goes; the rates already reported do
not change. Otherwise the record is left alone, the rerun file stays beside it, and
the mismatch is reported.

A rerun file is reused when it exists, so an interrupted pass resumes.
"""

from __future__ import annotations

import json
from pathlib import Path

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.episodes import more_episode_files, snapshot_step

__all__ = ["add_stages", "evaluations_without_stages", "staged_evaluations"]

STAGE_KEYS = ("stage_names", "episode_stages", "stage_counts")
RERUN_DIR = "stage_reruns"


def _policy_of(record: Path, run_dir: Path) -> Path:
    """The policy folder that ``record`` evaluated."""
    step = snapshot_step(record)
    return run_dir / "policy" if step is None else run_dir / "snapshots" / f"policy_{step:07d}"


def _evaluation_records(run_dir: Path) -> list[Path]:
    """The run's evaluation records: the final policy's (``eval.json`` and those of more
    episodes), then each snapshot's."""
    return [p for p in [run_dir / "eval.json", *more_episode_files(run_dir), *sorted(run_dir.glob("eval_step_*.json"))]
            if p.is_file()]


def evaluations_without_stages(run_dir: Path) -> list[tuple[Path, Path]]:
    """``[(record, policy folder)]`` for each evaluation record of ``run_dir`` without stages."""
    run_dir = Path(run_dir)
    return [(record, _policy_of(record, run_dir)) for record in _evaluation_records(run_dir)
            if "stage_counts" not in json.loads(record.read_text())]


def staged_evaluations(run_dir: Path) -> list[dict]:
    """Stages reached per evaluated policy of ``run_dir``: ``[{"step": snapshot step, or
    None for the final policy, "episodes", "stage_names", "stage_counts", "episode_stages",
    "seeds"}]``, the final policy's records pooled; only records with stages count."""
    pooled: dict = {}
    for record in _evaluation_records(Path(run_dir)):
        rec = json.loads(record.read_text())
        if "stage_counts" not in rec:
            continue
        step = snapshot_step(record)
        row = pooled.setdefault(step, {"step": step, "stage_names": rec["stage_names"], "episode_stages": [],
                                       "seeds": []})
        if rec["stage_names"] != row["stage_names"]:
            raise ValueError(f"{record}: stages {rec['stage_names']} differ from the run's other records' "
                             f"{row['stage_names']}")
        row["episode_stages"] += rec["episode_stages"]
        row["seeds"] += rec["seeds"]
    for row in pooled.values():  # the counts of the pooled episodes
        row["episodes"] = len(row["episode_stages"])
        row["stage_counts"] = {name: sum(bool(e[k]) for e in row["episode_stages"])
                               for k, name in enumerate(row["stage_names"])}
    return list(pooled.values())


def _rerun_path(record: Path, run_dir: Path) -> Path:
    """Where ``record``'s rerun goes: ``<run>/stage_reruns/`` (outside every folder whose
    records are read as evaluations), named after the record's path in the run."""
    return run_dir / RERUN_DIR / "__".join(record.relative_to(run_dir).parts)


def add_stages(cfg: dict, run_dir: str, record: str, policy_dir: str) -> dict:
    """Rerun the evaluation in ``record`` (a file in ``run_dir``) and add its stages (see
    the module docstring); a launcher task: ``{"record", "status": "ok" | "mismatch" |
    "failed", ...}``, never raises. It runs on the run config's ``device``."""
    from gap_rl.devices import resolve_device
    from gap_rl.experiment import evaluate_once, with_defaults

    run_dir, record, out = Path(run_dir), Path(record), {"record": str(record)}
    try:
        old = json.loads(record.read_text())
        seeds = old.get("seeds") or []
        if not seeds or seeds != list(range(seeds[0], seeds[0] + len(seeds))):
            raise ValueError(f"{record}: expected consecutive 'seeds', got {seeds[:5]}...")
        rerun_file = _rerun_path(record, run_dir)
        rerun_file.parent.mkdir(exist_ok=True)
        cfg = with_defaults(cfg)
        new = evaluate_once(cfg, Path(policy_dir), rerun_file, device=resolve_device(cfg["device"]),
                            episodes=len(seeds), seed=seeds[0])
        same = {k: new.get(k) == old.get(k) for k in ("seeds", "episode_success", "episode_lengths")}
        if not all(same.values()):
            return {**out, "status": "mismatch", "rerun": str(rerun_file),
                    "differs_in": [k for k, v in same.items() if not v]}
        if "stage_counts" not in new:
            raise ValueError(f"{rerun_file}: the rerun recorded no stages (the task has none?)")
        atomic_write_json(record, {**old, **{k: new[k] for k in STAGE_KEYS}, "stages_rerun": {
            "episode_success_and_lengths_equal": True, "seconds": new.get("seconds"),
            "env_steps_per_second": new.get("env_steps_per_second")}})
        rerun_file.unlink()
        if not any(rerun_file.parent.iterdir()):
            rerun_file.parent.rmdir()
        return {**out, "status": "ok", "stage_counts": new["stage_counts"]}
    except Exception as e:  # noqa: BLE001 - recorded and printed by the caller
        return {**out, "status": "failed", "error": f"{type(e).__name__}: {e}"}
