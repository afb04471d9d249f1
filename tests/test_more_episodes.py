"""More held-out episodes for finished runs: pooling, checks, top-up planning, the report."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from _run_records import evaluation_record as _evaluation
from _run_records import grid_run
from _run_records import run_config as _cfg

import gap_rl.grid.cli as grid_cli
from gap_rl.atomic import atomic_write_json
from gap_rl.grid.cli import more_episodes_main
from gap_rl.grid.episodes import EpisodeError, more_episodes_path, next_seed, pooled_episodes
from gap_rl.grid.launchers import InlineLauncher
from gap_rl.grid.more_episodes import add_episodes, plan_more_episodes
from gap_rl.grid.report import make_report
from gap_rl.grid.spec import Run


def _finished_run(root: Path, cfg: dict, success: list[bool]) -> Run:
    run = grid_run(cfg)
    evaluation = _evaluation(run.id, cfg["eval"]["seed"], success)
    atomic_write_json(root / run.id / "result.json", {
        "status": "ok", "run_id": run.id, "config": cfg, "config_hash": run.hash,
        "success_rate": evaluation["success_rate"],
        "metrics": {"success_rate": evaluation["success_rate"], "evaluation": evaluation,
                    "provenance": {"pretrained": True}}})
    return run


def _add(root: Path, run: Run, first: int, success: list[bool], policy_run: str | None = None) -> Path:
    path = more_episodes_path(root / run.id, first)
    atomic_write_json(path, _evaluation(policy_run or run.id, first, success))
    return path


def _result(root: Path, run: Run) -> dict:
    return json.loads((root / run.id / "result.json").read_text())


def test_pooled_episodes_puts_the_grids_evaluation_first_then_added_files_by_seed(tmp_path):
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    later = _add(tmp_path, run, 108, [True, True])
    sooner = _add(tmp_path, run, 104, [False, True, False, False])
    success, seeds, files = pooled_episodes(_result(tmp_path, run), tmp_path / run.id)
    assert seeds == list(range(100, 110))
    assert success == [True, False, False, False, False, True, False, False, True, True]
    assert files == [sooner, later]
    assert next_seed(_result(tmp_path, run), tmp_path / run.id) == 110


def test_an_added_file_of_another_policy_or_a_repeated_seed_is_refused(tmp_path):
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    bad = _add(tmp_path, run, 104, [True], policy_run="some-other-run")
    with pytest.raises(EpisodeError, match=r"eval_s0000104\.json: evaluates policy .*some-other-run"):
        pooled_episodes(_result(tmp_path, run), tmp_path / run.id)
    bad.unlink()
    _add(tmp_path, run, 103, [True, True])
    with pytest.raises(EpisodeError, match="episode seed 103 is already evaluated"):
        pooled_episodes(_result(tmp_path, run), tmp_path / run.id)


def test_an_added_file_without_matching_outcome_and_seed_lists_is_refused(tmp_path):
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    path = _add(tmp_path, run, 104, [True, False])
    record = json.loads(path.read_text())
    atomic_write_json(path, {**record, "seeds": [104]})
    with pytest.raises(EpisodeError, match="'episode_success' and 'seeds' of the same length"):
        pooled_episodes(_result(tmp_path, run), tmp_path / run.id)


def test_added_episodes_of_a_run_without_per_episode_outcomes_are_refused(tmp_path):
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    result = _result(tmp_path, run)
    del result["metrics"]["evaluation"]
    assert pooled_episodes(result, tmp_path / run.id)[0] == []  # nothing added: nothing to pool
    _add(tmp_path, run, 104, [True])
    with pytest.raises(EpisodeError, match="lists no per-episode outcomes"):
        pooled_episodes(result, tmp_path / run.id)


def test_a_grid_evaluation_whose_seeds_do_not_match_its_outcomes_is_refused_even_with_nothing_added(tmp_path):
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    result = _result(tmp_path, run)
    result["metrics"]["evaluation"]["seeds"] = [100, 101, 102]
    with pytest.raises(EpisodeError, match=r"result\.json metrics\.evaluation: .* got a list of 4 and a list of 3"):
        pooled_episodes(result, tmp_path / run.id)
    del result["metrics"]["evaluation"]["seeds"]  # outcomes without seeds: readable, but not poolable
    assert pooled_episodes(result, tmp_path / run.id) == ([True, False, False, False], None, [])
    _add(tmp_path, run, 104, [True])
    with pytest.raises(EpisodeError, match="lists no per-episode outcomes with their env seeds"):
        pooled_episodes(result, tmp_path / run.id)


def _fake_evaluate(cfg: dict, run_dir: Path, episodes: int) -> Path:
    """Stands in for gap_rl.experiment.evaluate_more_episodes: every other episode succeeds."""
    first = next_seed(json.loads((run_dir / "result.json").read_text()), run_dir)
    path = more_episodes_path(run_dir, first)
    atomic_write_json(path, _evaluation(run_dir.name, first, [i % 2 == 0 for i in range(episodes)]))
    return path


def test_top_up_adds_what_each_finished_run_lacks_and_a_rerun_adds_nothing(tmp_path):
    short = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    longer = _finished_run(tmp_path, _cfg("ss"), [False] * 4)
    _add(tmp_path, longer, 104, [False] * 6)
    unfinished = grid_run(_cfg("gap", seed=1))
    runs = [short, longer, unfinished]

    todo, not_done = plan_more_episodes(runs, tmp_path, total=12)
    assert [(r.id, n) for r, n in todo] == [(short.id, 8), (longer.id, 2)]
    assert not_done == [unfinished.id]
    records = add_episodes(todo, tmp_path, InlineLauncher(), evaluate=_fake_evaluate, progress=False)
    assert [r["status"] for r in records] == ["ok", "ok"]
    for run in (short, longer):
        _, seeds, _ = pooled_episodes(_result(tmp_path, run), tmp_path / run.id)
        assert seeds == list(range(100, 112))
    assert plan_more_episodes(runs, tmp_path, total=12)[0] == []


def test_a_failed_evaluation_is_reported_and_the_others_still_run(tmp_path):
    a = _finished_run(tmp_path, _cfg("gap"), [True] * 4)
    b = _finished_run(tmp_path, _cfg("ss"), [False] * 4)
    _add(tmp_path, a, 104, [True], policy_run="wrong")  # next_seed refuses run a's folder
    todo = [(a, 3), (b, 3)]
    records = {r["run_id"]: r for r in add_episodes(todo, tmp_path, InlineLauncher(), evaluate=_fake_evaluate,
                                                    progress=False)}
    assert records[a.id]["status"] == "failed" and "EpisodeError" in records[a.id]["error"]
    assert records[b.id]["status"] == "ok"


def test_the_report_pools_added_episodes_into_rates_intervals_and_differences(tmp_path):
    gap = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    ss = _finished_run(tmp_path, _cfg("ss"), [False] * 4)
    _add(tmp_path, gap, 104, [True, True, False, False])
    _add(tmp_path, ss, 104, [False, False, False, True])
    make_report(tmp_path, plots=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "2 run(s) were evaluated on more held-out episodes" in text
    assert "| 3/8 | 1 | 0.375 |" in text and "| 1/8 | 1 | 0.125 |" in text
    assert "| +0.250 |" in text  # the paired difference over the 8 shared episodes
    assert "| yes |" in text


def test_cli_refuses_a_total_below_one(tmp_path, capsys):
    (tmp_path / "smoke").mkdir()
    assert more_episodes_main(["--grid", "smoke", "--total", "0", "--results-root", str(tmp_path),
                               "--no-progress", "--no-report"]) == 2
    assert "--total: expected a positive episode count, got 0" in capsys.readouterr().err


def test_evaluate_more_episodes_continues_after_the_last_evaluated_seed(tmp_path, monkeypatch):
    experiment = pytest.importorskip("gap_rl.experiment")
    run = _finished_run(tmp_path, _cfg("gap"), [True, False, False, False])
    calls = []

    def fake_once(cfg, policy_dir, eval_file, *, device, episodes, seed):
        calls.append((Path(policy_dir), episodes, seed, cfg["eval"]["num_inference_steps"]))
        atomic_write_json(eval_file, _evaluation(run.id, seed, [False] * episodes))
        return json.loads(eval_file.read_text())

    monkeypatch.setattr(experiment, "evaluate_once", fake_once)
    first = experiment.evaluate_more_episodes(run.config, tmp_path / run.id, 5)
    second = experiment.evaluate_more_episodes(run.config, tmp_path / run.id, 3)
    assert (first.name, second.name) == ("eval_s0000104.json", "eval_s0000109.json")
    defaults = experiment.with_defaults(run.config)["eval"]["num_inference_steps"]
    assert calls == [(tmp_path / run.id / "policy", 5, 104, defaults), (tmp_path / run.id / "policy", 3, 109, defaults)]
    with pytest.raises(FileNotFoundError, match="the run has not finished"):
        experiment.evaluate_more_episodes(_cfg("ss"), tmp_path / "no-such-run", 3)
    with pytest.raises(ValueError, match="expected a positive count, got 0"):
        experiment.evaluate_more_episodes(run.config, tmp_path / run.id, 0)


@pytest.mark.parametrize("before", [None, "0"])
def test_no_progress_lasts_for_the_command_only(tmp_path, monkeypatch, before):
    """An in-process call with --no-progress must not silence the bars of whatever the
    caller runs next (it used to leave TQDM_DISABLE=1 behind, and later subprocesses of the
    same pytest process drew no stage bars)."""
    if before is None:
        monkeypatch.delenv("TQDM_DISABLE", raising=False)
    else:
        monkeypatch.setenv("TQDM_DISABLE", before)
    seen = []
    real = grid_cli._silence_progress_bars

    def spy():
        real()
        seen.append(os.environ.get("TQDM_DISABLE"))

    monkeypatch.setattr(grid_cli, "_silence_progress_bars", spy)
    (tmp_path / "smoke").mkdir()
    assert more_episodes_main(["--grid", "smoke", "--total", "0", "--results-root", str(tmp_path),
                               "--no-progress", "--no-report"]) == 2
    assert seen == ["1"]  # silenced while the command ran
    assert os.environ.get("TQDM_DISABLE") == before


def test_cli_names_a_grid_that_has_not_run_and_writes_no_report(tmp_path, capsys):
    assert more_episodes_main(["--grid", "smoke", "--total", "3", "--results-root", str(tmp_path),
                               "--no-progress"]) == 2
    assert f"grid smoke: no results folder {tmp_path / 'smoke'}; run the grid first" in capsys.readouterr().err
    assert not (tmp_path / "smoke").exists()
