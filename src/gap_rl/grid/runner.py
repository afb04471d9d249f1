"""Plan a grid (validate, collect shared artefacts, order them) and execute it.

Layout under ``results_dir`` (``results/<grid>/`` by default)::

    grid.json                  which runs the grid has (written when a launch starts)
    <run-id>/config.json       the resolved run config (written before the run starts)
    <run-id>/result.json       written once, atomically, when the run has finished
    <run-id>/error.json        the last failure (traceback); removed on success
    <run-id>/...               whatever run_experiment keeps (checkpoints) to resume
    _errors/artifact-*.json    shared artefacts that failed to build
    report/                    bench/report.py output

Shared artefacts live in ``shared_dir`` (``results/_shared`` by default), keyed by
their stable keys, so several grids reuse the same demos, caches and adapters.
"""

from __future__ import annotations

import json
import re
import statistics
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.api import ExperimentAPI
from gap_rl.grid.provenance import host_info, software_record
from gap_rl.grid.spec import Grid, GridError, Run

__all__ = [
    "Plan",
    "make_plan",
    "run_status",
    "run_progress",
    "run_line",
    "LOSS_LOG",
    "WALL_TIME_LOG",
    "read_scalar_log",
    "training_speed",
    "execute_plan",
    "execute_run",
    "execute_artifact",
    "artifacts_to_build",
    "format_plan",
    "RESULT_SCHEMA",
]

RESULT_SCHEMA = 1
#: where a run logs its training loss (``step,loss`` rows, more rows after each resume)
LOSS_LOG = Path("train/scalars/policy/loss.csv")
#: where a run logs the Unix time at which it logged each of those steps (``step,seconds`` rows)
WALL_TIME_LOG = Path("train/scalars/policy/wall_time.csv")


# ---------------------------------------------------------------- planning


@dataclass
class Plan:
    grid: Grid
    runs: list[Run]
    artifacts: list[Any]  # in build order (dependencies first)
    needs: dict[str, list[str]]  # run id -> artefact keys it lists
    users: Counter = field(default_factory=Counter)  # artefact key -> number of runs


def _toposort(arts: dict[str, Any]) -> list[Any]:
    order, state = [], {}

    def visit(key, chain):
        if state.get(key) == "done":
            return
        if state.get(key) == "visiting":
            raise GridError(f"artefact dependency cycle: {' -> '.join([*chain, key])}")
        state[key] = "visiting"
        for dep in arts[key].depends:
            if dep not in arts:
                raise GridError(f"artefact {key!r} depends on {dep!r}, which no run lists")
            visit(dep, [*chain, key])
        state[key] = "done"
        order.append(arts[key])

    for key in arts:  # first-seen order, dependencies pulled ahead
        visit(key, [])
    return order


def make_plan(grid: Grid, api: ExperimentAPI, runs: list[Run] | None = None) -> Plan:
    """Validate every run, then gather and order their shared artefacts.

    Raises :class:`GridError` listing every invalid run (each message names the key)
    before anything is built or run.
    """
    runs = grid.runs if runs is None else runs
    errors = []
    for run in runs:
        try:
            api.validate(run.config)
        except (ValueError, KeyError, TypeError) as e:
            errors.append(f"  {run.id}: {e}")
    if errors:
        shown = errors[:20] + ([f"  ... and {len(errors) - 20} more"] if len(errors) > 20 else [])
        raise GridError(
            f"grid {grid.name!r}: {len(errors)} of {len(runs)} run config(s) invalid; nothing was run:\n"
            + "\n".join(shown)
        )
    arts: dict[str, Any] = {}
    needs: dict[str, list[str]] = {}
    users: Counter = Counter()
    for run in runs:
        keys = []
        try:
            run_arts = list(api.artifacts(run.config))
        except (ValueError, KeyError, TypeError) as e:
            raise GridError(f"{run.id}: shared_artifacts failed: {e}") from e
        for art in run_arts:
            prev = arts.get(art.key)
            if prev is None:
                arts[art.key] = art
            elif prev.config != art.config:
                raise GridError(f"artefact key {art.key!r} is used with two different configs")
            if art.key not in keys:
                keys.append(art.key)
                users[art.key] += 1
        needs[run.id] = keys
    return Plan(grid=grid, runs=runs, artifacts=_toposort(arts), needs=needs, users=users)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_status(run: Run, results_dir: Path) -> str:
    """``done`` | ``failed`` (last attempt failed) | ``partial`` (started) | ``pending``."""
    d = results_dir / run.id
    res = _read_json(d / "result.json")
    if isinstance(res, dict) and res.get("config_hash") == run.hash and res.get("status") == "ok":
        return "done"
    if (d / "error.json").exists():
        return "failed"
    if d.exists() and any(d.iterdir()):
        return "partial"
    return "pending"


def read_scalar_log(path: Path) -> list[tuple[int, float]]:
    """A training log's ``(step, value)`` rows in the order logged (a resumed run logs some
    steps again); a last row still being written (no newline yet) is left out. Any other row
    that is not ``step,value`` raises ValueError naming the file."""
    rows = []
    for row in Path(path).read_text().split("\n")[:-1]:
        if not row:
            continue
        try:
            step, value = row.split(",")
            rows.append((int(step), float(value)))
        except ValueError:
            raise ValueError(f"{path}: expected rows 'step,value', got {row!r}") from None
    return rows


def training_speed(wall_times: list[tuple[int, float]], window: int = 20) -> float | None:
    """Steps a second over the last ``window`` logged intervals of the latest stretch of
    training (``wall_times``: :data:`WALL_TIME_LOG` rows). A stretch ends where the steps go
    back (a resumed run logs some steps again) or where one interval took over five times the
    typical time a step (a pause: a run stopped at a checkpoint and resumed later). None with
    fewer than two rows in that stretch."""
    rows = wall_times[-(window + 1):]
    start = max((i for i in range(1, len(rows)) if rows[i][0] <= rows[i - 1][0] or rows[i][1] < rows[i - 1][1]),
                default=0)
    rows = rows[start:]
    if len(rows) < 2:
        return None
    per_step = [(t1 - t0) / (s1 - s0) for (s0, t0), (s1, t1) in zip(rows, rows[1:])]
    typical = statistics.median(per_step)
    if typical > 0:
        rows = rows[max((i + 1 for i, p in enumerate(per_step) if p > 5 * typical), default=0):]
    if len(rows) < 2 or rows[-1][1] <= rows[0][1]:
        return None
    return (rows[-1][0] - rows[0][0]) / (rows[-1][1] - rows[0][1])


def _duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    if minutes < 1:
        return f"{round(seconds)} s"
    return f"{minutes // 60} h {minutes % 60} min" if minutes >= 60 else f"{minutes} min"


def _speed_and_time_left(d: Path, total: int | None, now: float) -> str:
    """``2.4 steps/s, about 1 h 30 min of training left``, or, when the run has logged nothing
    for ten of its log intervals (stopped, paused or failed), the speed it had and how long ago
    it last logged. Empty where the run logged no wall times (runs from before they were)."""
    try:
        wall_times = read_scalar_log(d / WALL_TIME_LOG) if (d / WALL_TIME_LOG).is_file() else []
    except ValueError as err:
        return f"wall-time log unreadable: {err}"
    speed = training_speed(wall_times)
    if speed is None:
        return ""
    (prev_step, _), (step, logged_at) = wall_times[-2:]
    idle = now - logged_at
    if idle > max(60.0, 10 * abs(step - prev_step) / speed):
        return f"{speed:.1f} steps/s until its last log, {_duration(idle)} ago"
    left = f", about {_duration((total - step) / speed)} of training left" if total and total > step else ""
    return f"{speed:.1f} steps/s{left}"


def run_progress(run: Run, results_dir: Path, now: float | None = None) -> str:
    """How far a started run has got, from its records: the last training step logged (of
    its ``train.steps``, when fixed), its recent speed and the training time left at that
    speed, the snapshots evaluated and whether the final policy was. ``now``: Unix seconds
    (default: the clock)."""
    from gap_rl.grid.episodes import snapshot_step

    d = results_dir / run.id
    parts = []
    try:
        logged = read_scalar_log(d / LOSS_LOG) if (d / LOSS_LOG).is_file() else []
    except ValueError as err:
        parts.append(f"loss log unreadable: {err}")
    else:
        if logged:
            total = (run.config.get("train") or {}).get("steps")
            parts.append(f"step {logged[-1][0]:,}" + (f" of {total:,}" if total else ""))
            speed = _speed_and_time_left(d, total, time.time() if now is None else now)
            if speed:
                parts.append(speed)
    evaluated = sorted(s for s in map(snapshot_step, d.glob("eval_step_*.json")) if s is not None)
    if evaluated:
        parts.append("snapshots evaluated at " + ", ".join(f"{s:,}" for s in evaluated))
    if (d / "eval.json").is_file():
        parts.append("final policy evaluated")
    return "; ".join(parts)


def run_line(run: Run, results_dir: Path, status: str) -> str:
    """A run's line in a grid listing: its status (:func:`run_status`), its id and, once
    started, how far it got."""
    progress = run_progress(run, results_dir) if status in ("partial", "failed") else ""
    return f"  [{status:>7}] {run.id}" + (f"  ({progress})" if progress else "")


def format_plan(plan: Plan, results_dir: Path) -> str:
    status = {r.id: run_status(r, results_dir) for r in plan.runs}
    counts = Counter(status.values())
    lines = [
        f"grid {plan.grid.name}: {len(plan.runs)} run(s) "
        f"({', '.join(f'{k} {counts[k]}' for k in ('done', 'partial', 'failed', 'pending') if counts[k])})",
        f"results: {results_dir}",
        "",
        f"shared artefacts, in build order ({len(plan.artifacts)}; "
        + ", ".join(f"{k} {v}" for k, v in sorted(Counter(a.kind for a in plan.artifacts).items()))
        + "):",
    ]
    unfinished = [r for r in plan.runs if status[r.id] != "done"]
    to_build = {a.key for a in artifacts_to_build(plan, unfinished)}
    for i, art in enumerate(plan.artifacts, 1):
        dep = f"  <- {', '.join(art.depends)}" if art.depends else ""
        skip = "" if art.key in to_build else "  -- not built: every run that needs it is done"
        lines.append(f"  {i:3d}. [{art.kind}] {art.key}  (used by {plan.users[art.key]} run(s)){dep}{skip}")
    lines += ["", "runs:"]
    lines += [run_line(run, results_dir, status[run.id]) for run in plan.runs]
    return "\n".join(lines)


# ---------------------------------------------------------------- worker tasks


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)[:150]


def execute_artifact(api: ExperimentAPI, artifact, shared_dir: str) -> dict:
    t0 = time.time()
    try:
        path = api.build(artifact, Path(shared_dir))
    except Exception as e:  # noqa: BLE001 - recorded, reported, dependants skipped
        return {
            "node": "artifact", "key": artifact.key, "status": "failed", "seconds": time.time() - t0,
            "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(),
        }
    return {"node": "artifact", "key": artifact.key, "status": "ok", "seconds": time.time() - t0,
            "path": str(path)}


def _error_record(run_id, run_hash, cfg, message, tb, previous) -> dict:
    return {
        "run_id": run_id,
        "config_hash": run_hash,
        "config": cfg,
        "error": message,
        "traceback": tb,
        "attempts": (previous or {}).get("attempts", 0) + 1,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "host": host_info(),
    }


def record_failure(run: Run, results_dir: Path, message: str, tb: str = "") -> None:
    d = results_dir / run.id
    prev = _read_json(d / "error.json")
    atomic_write_json(d / "error.json", _error_record(run.id, run.hash, run.config, message, tb, prev))


def execute_run(api: ExperimentAPI, run: Run, grid_name: str, results_dir: str, shared_dir: str) -> dict:
    """Run one config (resuming whatever run_experiment left in its folder) and record it.

    Never raises for an ordinary exception: the failure goes to error.json.
    """
    results_dir = Path(results_dir)
    run_dir = results_dir / run.id
    if run_status(run, results_dir) == "done":
        return {"node": "run", "key": run.id, "status": "skipped", "seconds": 0.0}
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / "config.json", {"run_id": run.id, "config_hash": run.hash, "config": run.config})
    started = time.time()
    try:
        metrics = api.run(run.config, run_dir, Path(shared_dir))
        if not isinstance(metrics, dict) or "success_rate" not in metrics:
            raise TypeError(f"run_experiment must return a dict with success_rate, got {metrics!r:.200}")
    except Exception as e:  # noqa: BLE001 - one failing run must not stop the grid
        message = f"{type(e).__name__}: {e}"
        prev = _read_json(run_dir / "error.json")
        atomic_write_json(
            run_dir / "error.json",
            _error_record(run.id, run.hash, run.config, message, traceback.format_exc(), prev),
        )
        return {"node": "run", "key": run.id, "status": "failed", "seconds": time.time() - started,
                "error": message}
    finished = time.time()
    cfg = run.config
    timings = dict(metrics.get("timings") or {})
    timings.update({"wall_s": finished - started, "started": started, "finished": finished})
    result = {
        "schema": RESULT_SCHEMA,
        "status": "ok",
        "grid": grid_name,
        "run_id": run.id,
        "config_hash": run.hash,
        "config": cfg,
        "metrics": metrics,
        "success_rate": metrics["success_rate"],
        "seeds": {
            "seed": cfg.get("seed"),
            "eval_seed": (cfg.get("eval") or {}).get("seed"),
        },
        "provenance": metrics.get("provenance"),
        "device": metrics.get("device"),  # where it ran (device, GPU name, backbone autocast)
        "param_counts": metrics.get("param_counts"),
        "timings": timings,
        **software_record(),
    }
    atomic_write_json(run_dir / "result.json", result)
    err = run_dir / "error.json"
    if err.exists():
        err.unlink()
    return {"node": "run", "key": run.id, "status": "ok", "seconds": finished - started}


# ---------------------------------------------------------------- scheduling


def artifacts_to_build(plan: Plan, runs) -> list:
    """The artefacts ``runs`` need and the artefacts those depend on, in the plan's build
    order: what :func:`execute_plan` builds for its unfinished runs (one already on disk is
    only found there)."""
    arts = {a.key: a for a in plan.artifacts}
    needed, stack = set(), [k for r in runs for k in plan.needs[r.id]]
    while stack:
        k = stack.pop()
        if k not in needed:
            needed.add(k)
            stack.extend(arts[k].depends)
    return [a for a in plan.artifacts if a.key in needed]


def prepare_runs(plan: Plan, api: ExperimentAPI, results_dir: Path) -> None:
    """``api.prepare`` for the unfinished runs: what they need from outside the grid (pretrained
    weights) is fetched before anything is built, so a checkpoint that cannot be had stops the
    grid at once rather than after its demos. Raises :class:`GridError` saying so."""
    todo = [r.config for r in plan.runs if run_status(r, Path(results_dir)) != "done"]
    if api.prepare is None or not todo:
        return
    try:
        api.prepare(todo)
    except (FileNotFoundError, ValueError) as e:
        raise GridError(f"grid {plan.grid.name!r}: {e}; nothing was built or run") from e


def execute_plan(
    plan: Plan,
    api: ExperimentAPI,
    launcher,
    results_dir: Path,
    shared_dir: Path,
    progress: bool = True,
) -> dict:
    """Build the artefacts the unfinished runs need (each once, dependencies first), then
    the runs as soon as their artefacts exist. Returns a summary dict."""
    from tqdm.auto import tqdm

    results_dir, shared_dir = Path(results_dir), Path(shared_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    shared_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(results_dir / "grid.json", {
        "name": plan.grid.name,
        "source": str(plan.grid.source) if plan.grid.source else None,
        "description": plan.grid.description,
        "report": plan.grid.report,
        "runs": [r.id for r in plan.grid.runs],  # the whole grid, also under --only
    })
    arts = {a.key: a for a in plan.artifacts}
    todo = [r for r in plan.runs if run_status(r, results_dir) != "done"]
    skipped = len(plan.runs) - len(todo)
    art_order = artifacts_to_build(plan, todo)

    # node -> unmet dependencies
    waiting: dict[tuple, set] = {}
    for a in art_order:
        waiting[("artifact", a.key)] = {("artifact", d) for d in a.depends}
    for r in todo:
        waiting[("run", r.id)] = {("artifact", k) for k in plan.needs[r.id]}
    runs_by_id = {r.id: r for r in todo}
    dependants: dict[tuple, list] = {}
    for node, deps in waiting.items():
        for d in deps:
            dependants.setdefault(d, []).append(node)

    summary = Counter()
    summary["skipped"] = skipped
    failed_runs, failed_arts = [], []
    in_flight: dict[Any, tuple] = {}
    bar = tqdm(total=len(todo), unit="run", desc=plan.grid.name, disable=not progress, dynamic_ncols=True)

    def postfix():
        running = sum(1 for n in in_flight.values() if n[0] == "run")
        building = sum(1 for n in in_flight.values() if n[0] == "artifact")
        bar.set_postfix(done=summary["ok"], running=running, failed=summary["failed"],
                        skipped=skipped, artefacts=f"{summary['artifacts_ok']}/{len(art_order)}"
                        + (f" (+{building})" if building else ""), refresh=True)

    def ready_nodes():
        return [n for n, deps in waiting.items() if not deps]

    def submit(node):
        del waiting[node]
        kind, key = node
        marker = object()  # counted as running while an inline launcher executes it in submit()
        in_flight[marker] = node
        postfix()
        del in_flight[marker]
        if kind == "artifact":
            h = launcher.submit(execute_artifact, api, arts[key], str(shared_dir))
        else:
            h = launcher.submit(execute_run, api, runs_by_id[key], plan.grid.name, str(results_dir), str(shared_dir))
        in_flight[h] = node

    def fail_dependants(node, why):
        for dep in dependants.get(node, []):
            if dep not in waiting:
                continue
            del waiting[dep]
            kind, key = dep
            if kind == "run":
                record_failure(runs_by_id[key], results_dir, f"not run: {why}")
                summary["failed"] += 1
                failed_runs.append(key)
                bar.update(1)
            else:
                summary["artifacts_failed"] += 1
                failed_arts.append(key)
            fail_dependants(dep, why)

    def finish(node, out):
        kind, key = node
        if kind == "artifact":
            if out.get("status") == "ok":
                summary["artifacts_ok"] += 1
                bar.write(f"artefact built: {key} ({out.get('seconds', 0):.1f}s)")
                for dep in dependants.get(node, []):
                    if dep in waiting:
                        waiting[dep].discard(node)
            else:
                summary["artifacts_failed"] += 1
                failed_arts.append(key)
                err = out.get("error", "unknown error")
                atomic_write_json(results_dir / "_errors" / f"artifact-{_slug(key)}.json",
                                  {"key": key, "error": err, "traceback": out.get("traceback", ""),
                                   "config": arts[key].config, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
                bar.write(f"artefact FAILED: {key}: {err}")
                fail_dependants(node, f"shared artefact {key} failed: {err}")
        else:
            status = out.get("status")
            if status == "ok":
                summary["ok"] += 1
            elif status == "skipped":
                summary["skipped"] += 1
            else:
                summary["failed"] += 1
                failed_runs.append(key)
                if out.get("status") == "lost":  # the worker died: the task recorded nothing
                    record_failure(runs_by_id[key], results_dir, out.get("error", "worker lost"))
                bar.write(f"run FAILED: {key}: {out.get('error')}")
            bar.update(1)
        postfix()

    postfix()
    try:
        while waiting or in_flight:
            for node in ready_nodes():
                if len(in_flight) >= launcher.capacity:
                    break
                submit(node)
                postfix()
            if not in_flight:
                break  # nothing can start (only possible after failures)
            for handle, out in launcher.wait(list(in_flight)):
                node = in_flight.pop(handle)
                finish(node, out)
    finally:
        bar.close()
        launcher.close()
    return {
        "runs": len(plan.runs),
        "ran_ok": summary["ok"],
        "skipped": summary["skipped"],
        "failed": summary["failed"],
        "failed_runs": failed_runs,
        "artifacts_built": summary["artifacts_ok"],
        "artifacts_failed": failed_arts,
    }
