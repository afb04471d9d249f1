"""Stages added to older evaluation records: only when the rerun reproduces every episode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from _run_records import evaluation_record, grid_run, run_config

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.episodes import more_episodes_path
from gap_rl.grid.report import make_report
from gap_rl.grid.stage_records import add_stages, evaluations_without_stages, staged_evaluations

NAMES = ["can_grasped", "can_lifted", "can_over_goal"]


def _finished_run(root: Path, success: list[bool]) -> tuple[dict, Path]:
    cfg = run_config("gap")
    run = grid_run(cfg)
    run_dir = root / run.id
    evaluation = {**evaluation_record(run.id, 100, success), "episode_lengths": [50] * len(success)}
    atomic_write_json(run_dir / "eval.json", evaluation)
    atomic_write_json(run_dir / "eval_step_0002000.json", {**evaluation, "policy": "snapshot"})
    atomic_write_json(run_dir / "result.json", {
        "status": "ok", "run_id": run.id, "config": cfg, "config_hash": run.hash,
        "success_rate": evaluation["success_rate"],
        "metrics": {"success_rate": evaluation["success_rate"], "evaluation": evaluation,
                    "curve": [{"step": 2000, "successes": sum(success), "episodes": len(success),
                               "success_rate": evaluation["success_rate"]},
                              {"step": 4000, "successes": sum(success), "episodes": len(success),
                               "success_rate": evaluation["success_rate"]}],
                    "provenance": {"pretrained": True}}})
    return cfg, run_dir


def _fake_rerun(experiment, monkeypatch, flip_episode: int | None = None):
    """``evaluate_once`` writing the stages of a rerun that reproduces the record (or
    flips one episode's success); records its calls."""
    calls = []

    def fake_once(cfg, policy_dir, eval_file, *, device, episodes, seed):
        calls.append((Path(policy_dir).name, episodes, seed))
        success = [i % 2 == 0 for i in range(episodes)]
        if flip_episode is not None:
            success[flip_episode] = not success[flip_episode]
        stages = [[True, ok, ok] for ok in success]
        atomic_write_json(eval_file, {**evaluation_record("run", seed, success), "episode_lengths": [50] * episodes,
                                      "stage_names": NAMES, "episode_stages": stages,
                                      "stage_counts": {n: sum(s[k] for s in stages) for k, n in enumerate(NAMES)}})
        return json.loads(eval_file.read_text())

    monkeypatch.setattr(experiment, "evaluate_once", fake_once)
    return calls


def test_a_rerun_that_reproduces_the_episodes_adds_their_stages(tmp_path, monkeypatch):
    experiment = pytest.importorskip("gap_rl.experiment")
    cfg, run_dir = _finished_run(tmp_path, [True, False, True, False])
    atomic_write_json(more_episodes_path(run_dir, 104), evaluation_record(run_dir.name, 104, [True, False]))
    calls = _fake_rerun(experiment, monkeypatch)
    todo = evaluations_without_stages(run_dir)
    assert [(r.name, p.name) for r, p in todo] == [
        ("eval.json", "policy"), ("eval_s0000104.json", "policy"), ("eval_step_0002000.json", "policy_0002000")]
    before = json.loads((run_dir / "eval.json").read_text())
    # (the added file lacks lengths; its rerun's lengths differ from None: refused)
    results = [add_stages(cfg, str(run_dir), str(r), str(p)) for r, p in todo]
    assert [r["status"] for r in results] == ["ok", "mismatch", "ok"]
    assert results[1]["differs_in"] == ["episode_lengths"]
    assert calls == [("policy", 4, 100), ("policy", 2, 104), ("policy_0002000", 4, 100)]
    after = json.loads((run_dir / "eval.json").read_text())
    assert after["stage_counts"] == {"can_grasped": 4, "can_lifted": 2, "can_over_goal": 2}
    assert {k: after[k] for k in before} == before  # the recorded outcomes are untouched
    assert after["stages_rerun"]["episode_success_and_lengths_equal"] is True
    # the mismatched rerun stays beside, outside the folders read as evaluations; the others went
    assert [p.name for p in (run_dir / "stage_reruns").iterdir()] == ["more_episodes__eval_s0000104.json"]
    assert [r.name for r, _ in evaluations_without_stages(run_dir)] == ["eval_s0000104.json"]

    rows = staged_evaluations(run_dir)
    assert [(r["step"], r["episodes"], r["stage_counts"]["can_lifted"]) for r in rows] == [(None, 4, 2), (2000, 4, 2)]
    make_report(tmp_path, plots=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Stages reached" in text and "`can_over_goal`" in text
    assert "| 4,000 | 4 | 4/4 [0.51, 1.00] | 2/4 [0.15, 0.85] | 2/4 [0.15, 0.85] |" in text  # the final policy


def test_a_rerun_with_another_outcome_leaves_the_record_alone(tmp_path, monkeypatch):
    experiment = pytest.importorskip("gap_rl.experiment")
    cfg, run_dir = _finished_run(tmp_path, [True, False, True, False])
    _fake_rerun(experiment, monkeypatch, flip_episode=1)
    before = (run_dir / "eval.json").read_text()
    out = add_stages(cfg, str(run_dir), str(run_dir / "eval.json"), str(run_dir / "policy"))
    assert out["status"] == "mismatch" and out["differs_in"] == ["episode_success"]
    assert (run_dir / "eval.json").read_text() == before
    assert Path(out["rerun"]).is_file()
    assert staged_evaluations(run_dir) == []


def test_a_record_without_consecutive_seeds_is_reported_not_raised(tmp_path):
    cfg, run_dir = _finished_run(tmp_path, [True, False])
    record = json.loads((run_dir / "eval.json").read_text())
    atomic_write_json(run_dir / "eval.json", {**record, "seeds": [100, 102]})
    out = add_stages(cfg, str(run_dir), str(run_dir / "eval.json"), str(run_dir / "policy"))
    assert out["status"] == "failed" and "consecutive 'seeds'" in out["error"]


def _staged_run(root: Path, method: str, stages: list[list[bool]], seed: int = 0) -> None:
    cfg = run_config(method, seed)
    run = grid_run(cfg)
    success = [False] * len(stages)
    record = {**evaluation_record(run.id, 100, success), "stage_names": NAMES, "episode_stages": stages,
              "stage_counts": {n: sum(s[k] for s in stages) for k, n in enumerate(NAMES)}}
    atomic_write_json(root / run.id / "eval.json", record)
    atomic_write_json(root / run.id / "result.json", {
        "status": "ok", "run_id": run.id, "config": cfg, "config_hash": run.hash, "success_rate": 0.0,
        "metrics": {"success_rate": 0.0, "evaluation": record, "provenance": {"pretrained": True}}})


def test_the_report_compares_two_methods_stage_by_stage_on_their_shared_episodes(tmp_path):
    _staged_run(tmp_path, "gap", [[True, True, False], [True, False, False], [True, False, False], [False] * 3])
    _staged_run(tmp_path, "ss", [[True, False, False], [False] * 3, [False] * 3, [False] * 3])
    make_report(tmp_path, plots=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "### Differences in stages reached" in text
    lines = {line.split("`")[1]: line for line in text.splitlines() if " − " in line and "| `can_" in line}
    assert sorted(lines) == NAMES
    assert "| +0.500 |" in lines["can_grasped"] and "| +0.250 |" in lines["can_lifted"]
    assert "| +0.000 |" in lines["can_over_goal"] and lines["can_grasped"].endswith("| yes |")


def test_the_report_pools_each_points_stages_over_the_seeds_that_evaluated_it(tmp_path):
    _staged_run(tmp_path, "gap", [[True, True, False], [True, False, False], [False] * 3, [False] * 3], seed=0)
    make_report(tmp_path, plots=False)
    assert "pooled over seeds" not in (tmp_path / "report" / "report.md").read_text()  # one seed: nothing to pool

    _staged_run(tmp_path, "gap", [[True, True, True], [True, True, False], [True, False, False], [False] * 3], seed=1)
    _staged_run(tmp_path, "ss", [[False] * 3] * 4, seed=0)
    make_report(tmp_path, plots=False)
    text = (tmp_path / "report" / "report.md").read_text()
    pooled = text.split("### Stages reached, pooled over seeds")[1].split("###")[0]
    rows = [line for line in pooled.splitlines() if line.startswith("| can |")]
    assert len(rows) == 1, rows  # SS has one seed: only GAP's point is pooled
    assert "| 0, 1 | – | 8 | 5/8 [0.31, 0.86] | 3/8 [0.14, 0.69] | 1/8 [0.02, 0.47] |" in rows[0]


def test_pooling_refuses_seeds_that_record_different_stages(tmp_path):
    from gap_rl.grid.report.tables import pooled_stage_rows

    def result(seed, names):
        ev = {"step": 2000, "episodes": 2, "stage_names": names, "stage_counts": {n: 1 for n in names},
              "episode_stages": [[True] * len(names), [False] * len(names)], "seeds": [100, 101]}
        return {"config": run_config("gap", seed), "stages_reached": [ev]}

    with pytest.raises(ValueError, match="different stages"):
        pooled_stage_rows([result(0, NAMES), result(1, NAMES[:2])])
