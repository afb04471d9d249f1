"""Stages for evaluations recorded before the env reported them (``bench/stage_eval.py``).

An evaluation is repeatable: the same policy on the same seeds runs the same episodes.
Each evaluation record of a finished run that lacks ``stage_counts`` (``eval.json``,
``eval_step_<step>.json``, ``more_episodes/eval_s<seed>.json``) is run again with the
run's evaluation settings on its own seeds, into ``<record>.rerun.json``. When every
episode's success and length are the ones recorded, the record gains the rerun's
stages (``stage_names``, ``episode_stages``, ``stage_counts``, and ``stages_rerun``
saying where they came from) and the rerun file goes; the rates already reported do
not change. Otherwise the record is left alone, the rerun file stays beside it, and
the mismatch is reported.
"""

from __future__ import annotations

import json
from pathlib import Path

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.episodes import MORE_EPISODES_DIR

__all__ = ["evaluations_without_stages", "add_stages"]

STAGE_KEYS = ("stage_names", "episode_stages", "stage_counts")


def _policy_of(record: Path, run_dir: Path) -> Path:
    """The policy folder that ``record`` evaluated."""
    if record.name.startswith("eval_step_"):
        return run_dir / "snapshots" / f"policy_{record.stem.removeprefix('eval_step_')}"
    return run_dir / "policy"


def evaluations_without_stages(run_dir: Path) -> list[tuple[Path, Path]]:
    """``[(record, policy folder)]`` for each evaluation record of ``run_dir`` without stages."""
    run_dir = Path(run_dir)
    records = [run_dir / "eval.json", *sorted(run_dir.glob("eval_step_*.json")),
               *sorted((run_dir / MORE_EPISODES_DIR).glob("eval_s*.json"))]
    out = []
    for record in records:
        if record.is_file() and "stage_counts" not in json.loads(record.read_text()):
            out.append((record, _policy_of(record, run_dir)))
    return out


def _rerun_path(record: Path) -> Path:
    return record.with_name(record.stem + ".rerun.json")


def add_stages(cfg: dict, record: str, policy_dir: str, device: str = "cpu") -> dict:
    """Rerun the evaluation in ``record`` and add its stages (see the module docstring);
    a launcher task: ``{"record", "status": "ok" | "mismatch" | "failed", ...}``, never raises."""
    from gap_rl.experiment import evaluate_once, with_defaults

    record, out = Path(record), {"record": str(record)}
    try:
        old = json.loads(record.read_text())
        seeds = old.get("seeds") or []
        if not seeds or seeds != list(range(seeds[0], seeds[0] + len(seeds))):
            raise ValueError(f"{record}: expected consecutive 'seeds', got {seeds[:5]}...")
        rerun_file = _rerun_path(record)
        new = evaluate_once(with_defaults(cfg), Path(policy_dir), rerun_file, device=device,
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
        return {**out, "status": "ok", "stage_counts": new["stage_counts"]}
    except Exception as e:  # noqa: BLE001 - recorded and printed by the caller
        return {**out, "status": "failed", "error": f"{type(e).__name__}: {e}"}
