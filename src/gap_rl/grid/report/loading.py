"""Reading a grid's results folder and the paper's numbers."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from gap_rl.grid.episodes import pooled_episodes
from gap_rl.grid.spec import REPO_ROOT
from gap_rl.grid.stage_records import staged_evaluations


@dataclass
class Results:
    results: list[dict]
    failed: list[dict]  # error.json records of runs without a result
    missing: list[str]  # run ids the grid lists but that have neither
    stale: list[str]  # result folders not in the grid's current run list
    grid: dict = field(default_factory=dict)


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def load_results(results_dir: Path) -> Results:
    results_dir = Path(results_dir)
    grid = _read(results_dir / "grid.json") or {}
    listed = grid.get("runs")
    results, failed, stale, seen = [], [], [], set()
    for d in sorted(p for p in results_dir.iterdir() if p.is_dir()):
        if d.name.startswith(("_", ".")) or d.name == "report":
            continue
        res = _read(d / "result.json")
        if listed is not None and d.name not in listed:
            if res is not None:
                stale.append(d.name)
            continue
        if isinstance(res, dict) and res.get("status") == "ok":
            success, seeds, added = pooled_episodes(res, d)
            res["episodes_pooled"] = {"success": success, "seeds": seeds, "added_files": [str(p) for p in added]}
            res["stages_reached"] = staged_evaluations(d)
            results.append(res)
            seen.add(d.name)
            continue
        err = _read(d / "error.json")
        if err is not None:
            failed.append(err)
            seen.add(d.name)
    missing = [r for r in (listed or []) if r not in seen]
    if listed:  # rows appear in the grid file's order
        pos = {rid: i for i, rid in enumerate(listed)}
        results.sort(key=lambda r: pos.get(r.get("run_id"), len(pos)))
    return Results(results=results, failed=failed, missing=missing, stale=stale, grid=grid)


def load_paper_results(path: Path | None = None) -> dict:
    for cand in [path] if path else [Path.cwd() / "configs" / "paper_results.yaml",
                                     REPO_ROOT / "configs" / "paper_results.yaml"]:
        if cand and Path(cand).is_file():
            return yaml.safe_load(Path(cand).read_text()) or {}
    return {}
