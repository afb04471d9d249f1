"""Do two runs agree where they overlap? (``bench/compare_runs.py``)

Training is seeded, so two runs of one config, or two runs of one schedule where one
stops earlier (``tool_hang_curve``'s 8,000 steps and ``tool_hang_16k``'s first 8,000),
should share their training demos, their initial adapter, their training loss at every
logged step and, at every step both evaluated on the same seeds, every episode. This
compares what two run folders (``results/<grid>/<id>`` or an export of one) both hold,
finished or not: a run still training is compared on its snapshots and logged loss so far.

A run resumed from a checkpoint before its last logged step logs those steps again; seeded,
the second pass must log what the first did, so each run's repeated steps are checked too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from gap_rl.grid.episodes import snapshot_step
from gap_rl.grid.runner import LOSS_LOG, read_scalar_log
from gap_rl.grid.spec import dotted_paths

__all__ = ["Check", "RunRecords", "compare_runs", "read_run"]

#: where a run folder keeps its training loss: a results folder, then an export
_LOSS_FILES = (LOSS_LOG, LOSS_LOG.relative_to("train"))
#: config paths that say where a run stops and what it snapshots, not what it trains
SCHEDULE_LENGTH_PATHS = ("train.steps", "train.snapshot_at", "train.checkpoint_every")
#: what the episodes of two evaluations on the same seeds are compared on
EPISODE_FIELDS = ("episode_success", "episode_lengths", "episode_stages")


@dataclass(frozen=True)
class Check:
    """One comparison: ``status`` is ``"same"``, ``"differs"`` or ``"not in both"``."""
    name: str
    status: str
    detail: str


@dataclass
class RunRecords:
    folder: Path
    config: dict
    result: dict | None
    loss: dict[int, float]
    #: steps logged more than once (a resume from an earlier checkpoint) -> every value logged
    repeated_loss: dict[int, list[float]]
    evaluations: dict[int, tuple[Path, dict]]  # training step -> (record file, record)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None


def _read_loss(folder: Path) -> tuple[dict[int, float], dict[int, list[float]]]:
    """The loss at each logged step (its last value) and the steps logged more than once."""
    for name in _LOSS_FILES:
        if (folder / name).is_file():
            logged: dict[int, list[float]] = {}
            for step, value in read_scalar_log(folder / name):
                logged.setdefault(step, []).append(value)
            return ({s: v[-1] for s, v in logged.items()},
                    {s: v for s, v in logged.items() if len(v) > 1})
    return {}, {}


def read_run(folder: Path) -> RunRecords:
    """A run folder's records; ``config.json`` is required, the rest is read where present."""
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(f"{folder}: no config.json; expected a run folder (results/<grid>/<run id>)")
    config = _read_json(folder / "config.json")["config"]
    result = _read_json(folder / "result.json") if (folder / "result.json").is_file() else None
    evaluations = {snapshot_step(p): (p, _read_json(p)) for p in sorted(folder.glob("eval_step_*.json"))}
    if (folder / "eval.json").is_file():
        trained = ((result or {}).get("metrics", {}).get("training") or {}).get("steps")
        steps = trained if trained is not None else (config.get("train") or {}).get("steps")
        if steps is None:
            raise ValueError(f"{folder / 'eval.json'}: the run's training steps are not recorded (expected "
                             f"result.json metrics.training.steps or config.json train.steps)")
        evaluations[int(steps)] = (folder / "eval.json", _read_json(folder / "eval.json"))
    return RunRecords(folder, config, result, *_read_loss(folder), evaluations)


def _short(digest: str | None) -> str:
    return digest[:8] if digest else "none"


def _config_check(a: RunRecords, b: RunRecords) -> Check:
    fa, fb = dotted_paths(a.config), dotted_paths(b.config)
    differing = sorted(k for k in set(fa) | set(fb) if fa.get(k, "(unset)") != fb.get(k, "(unset)"))
    trajectory = [k for k in differing if k not in SCHEDULE_LENGTH_PATHS]
    listed = "; ".join(f"{k}: {fa.get(k, '(unset)')} against {fb.get(k, '(unset)')}" for k in differing)
    if trajectory:
        return Check("config", "differs", listed)
    return Check("config", "same", "identical" if not differing else
                 f"the same training, to different lengths ({listed})")


def _provenance_checks(a: RunRecords, b: RunRecords) -> list[Check]:
    """Training demos and initial adapter, from the finished runs' results."""
    if a.result is None or b.result is None:
        unfinished = ", ".join(str(r.folder) for r in (a, b) if r.result is None)
        return [Check(name, "not in both", f"no result.json yet in {unfinished}")
                for name in ("training demos", "initial adapter")]
    checks = []
    for name, path in (("training demos", ("demos", "content_sha256")), ("initial adapter", ("init", "weights_sha256"))):
        da, db = (r.result.get("metrics", {}).get(path[0], {}).get(path[1]) for r in (a, b))
        if da is None and db is None:
            checks.append(Check(name, "same", "none in either (no pre-trained init)"))
        elif da == db:
            checks.append(Check(name, "same", f"{path[1]} {_short(da)}"))
        else:
            checks.append(Check(name, "differs", f"{path[1]} {_short(da)} against {_short(db)}"))
    return checks


def _loss_check(a: RunRecords, b: RunRecords) -> Check:
    without = [str(r.folder) for r in (a, b) if not r.loss]
    if without:
        return Check("training loss", "not in both", f"no training loss log ({', '.join(map(str, _LOSS_FILES))}) in "
                                                     f"{', '.join(dict.fromkeys(without))}")
    shared = sorted(set(a.loss) & set(b.loss))
    if not shared:
        return Check("training loss", "not in both", "no logged step in common")
    differing = [s for s in shared if a.loss[s] != b.loss[s]]
    span = f"steps {shared[0]}-{shared[-1]}"
    if not differing:
        return Check("training loss", "same", f"equal at all {len(shared)} shared logged steps ({span})")
    worst = max(differing, key=lambda s: abs(a.loss[s] - b.loss[s]))
    return Check("training loss", "differs",
                 f"{len(differing)} of {len(shared)} shared logged steps differ ({span}); first at step "
                 f"{differing[0]}, largest at step {worst}: {a.loss[worst]:.6g} against {b.loss[worst]:.6g}")


def _repeated_loss_check(label: str, run: RunRecords) -> Check:
    """A resumed run's steps logged twice: the same loss both times."""
    name = f"resumed loss of run {label}"
    steps = sorted(run.repeated_loss)
    differing = [s for s in steps if len(set(run.repeated_loss[s])) > 1]
    span = f"{len(steps)} step(s), {steps[0]}-{steps[-1]}"
    if differing:
        first = differing[0]
        return Check(name, "differs", f"{span}: {len(differing)} logged different values after a resume, "
                                      f"first step {first}: {run.repeated_loss[first]}")
    return Check(name, "same", f"{span}: each logged the same value again after a resume")


def _evaluation_check(step: int, ra: dict, rb: dict) -> Check:
    name = f"evaluation at step {step}"
    seeds = ra.get("seeds")
    if not seeds or not rb.get("seeds"):
        return Check(name, "not in both", "a record without its episodes' seeds")
    if seeds != rb["seeds"]:
        return Check(name, "not in both", "evaluated on different seeds")
    fields = [f for f in EPISODE_FIELDS if f in ra and f in rb]
    differing = {f: sum(x != y for x, y in zip(ra[f], rb[f])) for f in fields}
    where = f"{len(seeds)} episodes (seeds {seeds[0]}-{seeds[-1]})"
    compared = ", ".join(f.removeprefix("episode_") for f in fields)
    if any(differing.values()):
        what = "; ".join(f"{f.removeprefix('episode_')} of {k}" for f, k in differing.items() if k)
        return Check(name, "differs", f"{where}: {what} episode(s) differ "
                                      f"({ra.get('successes')} against {rb.get('successes')} successes)")
    return Check(name, "same", f"{where}: {compared} equal ({ra.get('successes')} successes)")


def compare_runs(a: Path, b: Path) -> list[Check]:
    """Every comparison of two run folders, config and provenance first, then the loss, then the
    evaluations at the training steps both evaluated."""
    ra, rb = read_run(a), read_run(b)
    checks = [_config_check(ra, rb), *_provenance_checks(ra, rb), _loss_check(ra, rb)]
    checks += [_repeated_loss_check(label, r) for label, r in (("A", ra), ("B", rb)) if r.repeated_loss]
    shared = sorted(set(ra.evaluations) & set(rb.evaluations))
    checks += [_evaluation_check(s, ra.evaluations[s][1], rb.evaluations[s][1]) for s in shared]
    if not shared:
        checks.append(Check("evaluations", "not in both", "no training step evaluated in both"))
    return checks
