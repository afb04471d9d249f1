"""bench/export_runs.py: finished runs' records without their weights, read back as results."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from _run_records import evaluation_record as _evaluation
from _run_records import grid_run as _run
from _run_records import run_config as _cfg

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.cli import export_runs_main
from gap_rl.grid.episodes import more_episodes_path
from gap_rl.grid.export import export_run, export_runs
from gap_rl.grid.report import make_report
from gap_rl.grid.runner import run_status
from gap_rl.grid.spec import Run

RECORDS = {"config.json", "result.json", "eval.json", "eval_step_0000002.json", "policy.json",
           "more_episodes/eval_s0000104.json", "scalars/policy/loss.csv"}


def _finished_run(root: Path, cfg: dict, success: list[bool]) -> Run:
    """A run folder as a grid leaves it: records beside weights, checkpoints and snapshots."""
    run = _run(cfg)
    d = root / run.id
    evaluation = _evaluation(run.id, 100, success)
    atomic_write_json(d / "config.json", cfg)
    atomic_write_json(d / "eval.json", evaluation)
    atomic_write_json(d / "eval_step_0000002.json", _evaluation(f"{run.id}/snapshots", 100, success[::-1]))
    atomic_write_json(more_episodes_path(d, 104), _evaluation(run.id, 104, [True, False]))
    atomic_write_json(d / "policy" / "policy.json", {"method": cfg["method"]})
    (d / "policy" / "policy.safetensors").write_bytes(b"\0" * 64)
    (d / "train" / "scalars" / "policy").mkdir(parents=True)
    (d / "train" / "scalars" / "policy" / "loss.csv").write_text("step,value\n1,0.5\n2,0.25\n")
    (d / "train" / "checkpoint.pt").write_bytes(b"\0" * 64)
    (d / "snapshots").mkdir()
    (d / "snapshots" / "step_0000002.safetensors").write_bytes(b"\0" * 64)
    atomic_write_json(d / "result.json", {
        "status": "ok", "run_id": run.id, "config": cfg, "config_hash": run.hash,
        "success_rate": evaluation["success_rate"],
        "metrics": {"success_rate": evaluation["success_rate"], "evaluation": evaluation,
                    "provenance": {"pretrained": True}}})
    return run


def _files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}


def test_an_exported_run_holds_its_records_unchanged_and_no_weights(tmp_path):
    run = _finished_run(tmp_path / "results", _cfg("gap"), [True, False, False, True])
    src = tmp_path / "results" / run.id
    dest = export_run(src, tmp_path / "docs")
    assert dest == tmp_path / "docs" / run.id
    assert _files(dest) == RECORDS
    assert (dest / "policy.json").read_bytes() == (src / "policy" / "policy.json").read_bytes()
    assert (dest / "scalars/policy/loss.csv").read_bytes() == (src / "train/scalars/policy/loss.csv").read_bytes()
    for name in RECORDS - {"policy.json", "scalars/policy/loss.csv"}:
        assert (dest / name).read_bytes() == (src / name).read_bytes(), name


def test_exporting_again_replaces_the_earlier_export_whole(tmp_path):
    run = _finished_run(tmp_path / "results", _cfg("gap"), [True, False, False, True])
    dest = export_run(tmp_path / "results" / run.id, tmp_path / "docs")
    (dest / "stale.json").write_text("{}")
    more_episodes_path(tmp_path / "results" / run.id, 104).unlink()
    export_run(tmp_path / "results" / run.id, tmp_path / "docs")
    assert _files(dest) == RECORDS - {"more_episodes/eval_s0000104.json"}
    assert [p.name for p in (tmp_path / "docs").iterdir()] == [run.id]  # no temporary folder left behind


def test_only_finished_runs_are_exported_and_the_others_are_named(tmp_path):
    results = tmp_path / "results"
    done = _finished_run(results, _cfg("gap"), [True, False, False, True])
    started = _run(_cfg("ss"))
    (results / started.id / "train").mkdir(parents=True)
    other = _finished_run(results, _cfg("gap", seed=1), [True, True, False, False])
    stale = _run({**other.config, "num_demos": 15})
    shutil.copytree(results / other.id, results / stale.id)  # a result.json of another config: not this run's
    summary = export_runs([done, started, stale], results, tmp_path / "docs")
    assert summary.exported == [tmp_path / "docs" / done.id]
    assert summary.unfinished == [started.id, stale.id]
    assert sorted(p.name for p in (tmp_path / "docs").iterdir()) == [done.id]


def test_an_export_reads_back_as_results_the_report_and_the_grid_accept(tmp_path):
    results = tmp_path / "results"
    runs = [_finished_run(results, _cfg(m, s), [s == 0, m == "gap", True, False]) for m in ("gap", "ss") for s in (0, 1)]
    export_runs(runs, results, tmp_path / "docs")
    ours = make_report(results, out_dir=tmp_path / "rep_results", plots=False)
    theirs = make_report(tmp_path / "docs", out_dir=tmp_path / "rep_docs", plots=False)
    assert ours["results"] == theirs["results"] == 4
    assert (tmp_path / "rep_docs" / "report.csv").read_text() == (tmp_path / "rep_results" / "report.csv").read_text()
    back = tmp_path / "fresh_results"
    shutil.copytree(tmp_path / "docs", back)
    assert [run_status(r, back) for r in runs] == ["done"] * 4


def test_an_export_copied_back_into_results_exports_again_with_every_record(tmp_path):
    """The way to resume a grid on a machine without its results: copy the committed exports
    into results/<grid>/, run the grid, export it all again. The copied-back runs hold their
    records under the exported names, and must not lose them (policy.json, scalars/)."""
    run = _finished_run(tmp_path / "results", _cfg("gap"), [True, False, False, True])
    first = export_run(tmp_path / "results" / run.id, tmp_path / "docs")
    back = tmp_path / "fresh_results" / run.id
    shutil.copytree(first, back)
    again = export_run(back, tmp_path / "docs_again")
    assert _files(again) == RECORDS
    for name in RECORDS:
        assert (again / name).read_bytes() == (first / name).read_bytes(), name


def test_the_command_exports_a_grids_selected_runs(tmp_path, capsys):
    grid_file = tmp_path / "g.yaml"
    grid_file.write_text(json.dumps({"name": "g", "base": _cfg("gap"), "axes": {"method": ["gap", "ss"]}}))
    from gap_rl.grid.spec import load_grid

    gap, ss = load_grid(str(grid_file)).runs
    _finished_run(tmp_path / "results" / "g", gap.config, [True, False, False, True])
    _finished_run(tmp_path / "results" / "g", ss.config, [False, False, False, True])
    rc = export_runs_main(["--grid", str(grid_file), "--only", "method=gap", "--to", str(tmp_path / "docs"),
                           "--results-root", str(tmp_path / "results")])
    assert rc == 0
    assert [p.name for p in (tmp_path / "docs").iterdir()] == [gap.id]
    assert "1 run(s) exported" in capsys.readouterr().out


def test_the_command_names_a_grid_that_has_not_run(tmp_path, capsys):
    grid_file = tmp_path / "g.yaml"
    grid_file.write_text(json.dumps({"name": "g", "base": _cfg("gap"), "axes": {"method": ["gap"]}}))
    rc = export_runs_main(["--grid", str(grid_file), "--to", str(tmp_path / "docs"),
                           "--results-root", str(tmp_path / "results")])
    assert rc == 2
    assert f"grid g: no results folder {tmp_path / 'results' / 'g'}" in capsys.readouterr().err
    assert not (tmp_path / "docs").exists()


def _started_run(root: Path, cfg: dict) -> Run:
    """A run stopped mid-training: config, loss so far, one snapshot evaluated, weights."""
    run = _run(cfg)
    d = root / run.id
    atomic_write_json(d / "config.json", cfg)
    atomic_write_json(d / "eval_step_0000002.json", _evaluation(f"{run.id}/snapshots", 100, [True, False]))
    (d / "train" / "scalars" / "policy").mkdir(parents=True)
    (d / "train" / "scalars" / "policy" / "loss.csv").write_text("1,0.5\n2,0.25\n")
    (d / "train" / "checkpoint.pt").write_bytes(b"\0" * 64)
    return run


def test_unfinished_runs_records_so_far_go_to_their_own_folder_without_a_result(tmp_path):
    results = tmp_path / "results"
    done = _finished_run(results, _cfg("gap"), [True, False, False, True])
    started = _started_run(results, _cfg("ss"))
    other = _finished_run(results, _cfg("gap", seed=1), [True, True, False, False])
    stale = _run({**other.config, "num_demos": 15})
    shutil.copytree(results / other.id, results / stale.id)  # another config's result.json
    pending = _run(_cfg("ss", seed=1))

    summary = export_runs([done, started, stale, pending], results, tmp_path / "docs", tmp_path / "partial")

    assert summary.exported == [tmp_path / "docs" / done.id]
    assert summary.unfinished == [started.id, stale.id, pending.id]
    assert summary.exported_unfinished == [tmp_path / "partial" / started.id, tmp_path / "partial" / stale.id]
    assert _files(tmp_path / "partial" / started.id) == {"config.json", "eval_step_0000002.json",
                                                         "scalars/policy/loss.csv"}
    assert "result.json" not in _files(tmp_path / "partial" / stale.id)
    assert [run_status(r, tmp_path / "partial") for r in (started, stale)] == ["partial", "partial"]
    assert make_report(tmp_path / "partial", out_dir=tmp_path / "rep", plots=False)["results"] == 0


def test_exporting_an_unfinished_run_needs_its_config(tmp_path):
    (tmp_path / "run" / "train").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no config.json, the run has not started"):
        export_run(tmp_path / "run", tmp_path / "partial", unfinished=True)
    with pytest.raises(FileNotFoundError, match="no result.json, the run has not finished"):
        export_run(tmp_path / "run", tmp_path / "docs")


def test_the_command_keeps_unfinished_exports_apart(tmp_path, capsys):
    grid_file = tmp_path / "g.yaml"
    grid_file.write_text(json.dumps({"name": "g", "base": _cfg("gap"), "axes": {"method": ["gap", "ss"]}}))
    from gap_rl.grid.spec import load_grid

    gap, ss = load_grid(str(grid_file)).runs
    _finished_run(tmp_path / "results" / "g", gap.config, [True, False, False, True])
    _started_run(tmp_path / "results" / "g", ss.config)
    common = ["--grid", str(grid_file), "--results-root", str(tmp_path / "results"), "--to", str(tmp_path / "docs")]
    assert export_runs_main([*common, "--unfinished-to", str(tmp_path / "partial")]) == 0
    out = capsys.readouterr().out
    assert f"records so far exported to {tmp_path / 'partial' / ss.id}" in out
    assert "1 not finished (1 of them exported to" in out
    assert [p.name for p in (tmp_path / "partial").iterdir()] == [ss.id]
    with pytest.raises(SystemExit):
        export_runs_main([*common, "--unfinished-to", str(tmp_path / "docs")])
    assert "--unfinished-to: expected a folder other than --to" in capsys.readouterr().err
