"""Copy finished runs' records, without weights, to a folder that can be committed.

A run folder holds tens of MB of weights and checkpoints; what a report, a reader and a
later grid need is a few hundred KB of JSON and CSV. An exported run keeps those files under
the same names (``policy/policy.json`` becomes ``policy.json``, ``train/scalars/`` becomes
``scalars/``), so ``bench/report.py`` reads an export folder as it reads ``results/<grid>``,
and copying an exported run back into ``results/<grid>/`` makes the grid count it as done
(its ``result.json`` carries the config hash). Topping it up with more episodes still needs
the weights, which stay behind.

A run that has not finished can be exported to a folder of its own (``unfinished_root``): its
records so far (config, training scalars, the snapshots' evaluations that landed), never a
``result.json``, so neither a report nor a grid takes it for a finished run;
``bench/compare_runs.py`` reads it.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gap_rl.grid.runner import run_status
from gap_rl.grid.spec import Run

__all__ = ["ExportSummary", "export_run", "export_runs", "record_files"]

# path inside the exported run -> where a run folder holds it: its own name first, then its
# exported name (an exported run copied back into results/<grid>/, which then exports again)
_RECORDS = {
    "config.json": ("config.json",),
    "result.json": ("result.json",),
    "eval.json": ("eval.json",),
    "policy.json": ("policy/policy.json", "policy.json"),
}
_RECORD_GLOBS = ("eval_step_*.json", "more_episodes/*.json")
_RECORD_TREES = {"scalars": ("train/scalars", "scalars")}


@dataclass
class ExportSummary:
    exported: list[Path] = field(default_factory=list)
    unfinished: list[str] = field(default_factory=list)
    #: the unfinished runs' exports of their records so far (with ``unfinished_root``)
    exported_unfinished: list[Path] = field(default_factory=list)


def record_files(run_dir: Path) -> dict[Path, Path]:
    """The run's record files: source path -> path relative to the exported run."""
    files = {}
    for dst, sources in _RECORDS.items():
        src = next((run_dir / s for s in sources if (run_dir / s).is_file()), None)
        if src is not None:
            files[src] = Path(dst)
    for pattern in _RECORD_GLOBS:
        files.update({f: f.relative_to(run_dir) for f in sorted(run_dir.glob(pattern)) if f.is_file()})
    for dst, sources in _RECORD_TREES.items():
        tree = next((run_dir / s for s in sources if (run_dir / s).is_dir()), None)
        if tree is not None:
            files.update({f: Path(dst) / f.relative_to(tree) for f in sorted(tree.rglob("*")) if f.is_file()})
    return files


def export_run(run_dir: Path, dest_root: Path, *, unfinished: bool = False) -> Path:
    """Copy ``run_dir``'s records to ``dest_root/<run id>/``, replacing an earlier export whole;
    with ``unfinished``, those of a run still training (or stopped), less any ``result.json``.

    The copy is built beside its target and renamed into place, so an interrupted export
    leaves the earlier one (or nothing), never a mix.
    """
    run_dir, dest_root = Path(run_dir), Path(dest_root)
    needed = "config.json" if unfinished else "result.json"
    if not (run_dir / needed).is_file():
        raise FileNotFoundError(f"{run_dir}: no {needed}, "
                                + ("the run has not started" if unfinished else "the run has not finished")
                                + "; nothing to export")
    files = record_files(run_dir)
    if unfinished:
        files.pop(run_dir / "result.json", None)  # a failed attempt's, or another config's
    dest = dest_root / run_dir.name
    tmp = dest_root / f".{run_dir.name}.export-{os.getpid()}"
    old = dest_root / f".{run_dir.name}.replaced-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for src, rel in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, tmp / rel)
        if dest.exists():
            dest.rename(old)
        try:
            tmp.rename(dest)
        except OSError:
            if old.exists():
                old.rename(dest)
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return dest


def export_runs(runs: Sequence[Run], results_dir: Path, dest_root: Path,
                unfinished_root: Path | None = None) -> ExportSummary:
    """Export each of ``runs`` that is done in ``results_dir``; list the others as unfinished,
    and export the records so far of those started to ``unfinished_root`` when given."""
    results_dir, summary = Path(results_dir), ExportSummary()
    for run in runs:
        status = run_status(run, results_dir)
        if status == "done":
            summary.exported.append(export_run(results_dir / run.id, dest_root))
            continue
        summary.unfinished.append(run.id)
        if unfinished_root is not None and (results_dir / run.id / "config.json").is_file():
            summary.exported_unfinished.append(export_run(results_dir / run.id, unfinished_root, unfinished=True))
    return summary
