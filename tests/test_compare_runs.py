"""bench/compare_runs.py: two runs of one schedule agree where they overlap, and say where not."""

from __future__ import annotations

import json
from pathlib import Path

from _run_records import evaluation_record, run_config

from gap_rl.grid.cli import compare_runs_main
from gap_rl.grid.compare import compare_runs


def _run_folder(root: Path, name: str, steps: int, *, lr=3e-4, losses=None, evals=None, finished=True,
                demos="d1" * 32) -> Path:
    """A run folder as bench/run.py writes it: config, loss log every 2 steps, an evaluation
    record per snapshot (``evals``: step -> (success, lengths)) and, when finished, eval.json
    and result.json."""
    cfg = {**run_config("ss"), "train": {"steps": steps, "lr": lr, "snapshot_at": [4]}}
    folder = root / name
    (folder / "train" / "scalars" / "policy").mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"config": cfg, "config_hash": name, "run_id": name}))
    losses = losses or {s: 1.0 / s for s in range(2, steps + 1, 2)}
    (folder / "train" / "scalars" / "policy" / "loss.csv").write_text(
        "".join(f"{s},{v!r}\n" for s, v in losses.items()))
    for step, (success, lengths) in (evals or {}).items():
        record = {**evaluation_record(name, 100, success), "episode_lengths": lengths,
                  "episode_stages": [[s, False] for s in success]}
        target = folder / ("eval.json" if step == steps else f"eval_step_{step:07d}.json")
        if step == steps and not finished:
            continue
        target.write_text(json.dumps(record))
    if finished:
        (folder / "result.json").write_text(json.dumps(
            {"metrics": {"demos": {"content_sha256": demos}}, "config": cfg}))
    return folder


SNAP = ([True, False, False], [40, 90, 90])
FINAL = ([True, True, False], [35, 50, 90])


def _status(checks) -> dict:
    return {c.name: c.status for c in checks}


def test_a_shorter_run_of_the_same_schedule_agrees_on_every_shared_step(tmp_path, capsys):
    short = _run_folder(tmp_path, "short", 8, evals={4: SNAP, 8: FINAL})
    long = _run_folder(tmp_path, "long", 16, evals={4: SNAP, 8: FINAL, 16: ([False] * 3, [90] * 3)})
    checks = compare_runs(short, long)
    assert _status(checks) == {"config": "same", "training demos": "same", "initial adapter": "same",
                               "training loss": "same", "evaluation at step 4": "same",
                               "evaluation at step 8": "same"}
    config = next(c for c in checks if c.name == "config")
    assert "train.steps: 8 against 16" in config.detail
    assert "equal at all 4 shared logged steps (steps 2-8)" in next(c.detail for c in checks if c.name == "training loss")
    assert compare_runs_main([str(short), str(long)]) == 0
    assert "6 of 6 checks without a difference" in capsys.readouterr().out


def test_one_differing_episode_length_loss_or_demo_file_is_named(tmp_path, capsys):
    a = _run_folder(tmp_path, "a", 8, evals={4: SNAP, 8: FINAL})
    b = _run_folder(tmp_path, "b", 8, losses={2: 0.5, 4: 0.25, 6: 0.2, 8: 0.125}, demos="e2" * 32,
                    evals={4: SNAP, 8: (FINAL[0], [35, 51, 90])})
    checks = {c.name: c for c in compare_runs(a, b)}
    assert checks["evaluation at step 8"].status == "differs"
    assert "lengths of 1 episode(s) differ" in checks["evaluation at step 8"].detail
    assert checks["evaluation at step 4"].status == "same"
    assert checks["training loss"].status == "differs"
    assert "1 of 4 shared logged steps differ" in checks["training loss"].detail
    assert "first at step 6" in checks["training loss"].detail
    assert checks["training demos"].status == "differs" and "d1d1d1d1 against e2e2e2e2" in checks["training demos"].detail
    assert compare_runs_main([str(a), str(b)]) == 1
    assert "differs: training demos, training loss, evaluation at step 8" in capsys.readouterr().out


def test_a_run_still_training_is_compared_on_what_it_has(tmp_path):
    done = _run_folder(tmp_path, "done", 8, evals={4: SNAP, 8: FINAL})
    running = _run_folder(tmp_path, "running", 16, losses={2: 0.5, 4: 0.25}, evals={4: SNAP}, finished=False)
    status = _status(compare_runs(done, running))
    assert status["training demos"] == "not in both" and status["initial adapter"] == "not in both"
    assert status["training loss"] == "same" and status["evaluation at step 4"] == "same"
    assert "evaluation at step 8" not in status


def test_a_different_training_config_or_other_seeds_are_not_called_agreement(tmp_path):
    a = _run_folder(tmp_path, "a", 8, evals={4: SNAP})
    b = _run_folder(tmp_path, "b", 8, lr=1e-3, evals={})
    record = json.loads((a / "eval_step_0000004.json").read_text())
    (b / "eval_step_0000004.json").write_text(json.dumps({**record, "seeds": [200, 201, 202]}))
    checks = {c.name: c for c in compare_runs(a, b)}
    assert checks["config"].status == "differs" and "train.lr: 0.0003 against 0.001" in checks["config"].detail
    assert checks["evaluation at step 4"].status == "not in both"


def test_a_folder_that_is_not_a_run_is_refused_by_name(tmp_path, capsys):
    a = _run_folder(tmp_path, "a", 8)
    (tmp_path / "empty").mkdir()
    assert compare_runs_main([str(a), str(tmp_path / "empty")]) == 2
    assert f"{tmp_path / 'empty'}: no config.json" in capsys.readouterr().err
    b = _run_folder(tmp_path, "b", 8, evals={8: FINAL}, finished=True)
    config = json.loads((b / "config.json").read_text())
    del config["config"]["train"]["steps"]
    (b / "config.json").write_text(json.dumps(config))  # and its result.json records no training steps
    assert compare_runs_main([str(a), str(b)]) == 2
    assert f"{b / 'eval.json'}: the run's training steps are not recorded" in capsys.readouterr().err


def test_a_run_without_a_loss_log_is_named(tmp_path):
    a = _run_folder(tmp_path, "a", 8)
    b = _run_folder(tmp_path, "b", 8)
    (b / "train" / "scalars" / "policy" / "loss.csv").unlink()
    loss = next(c for c in compare_runs(a, b) if c.name == "training loss")
    assert loss.status == "not in both" and str(b) in loss.detail and str(a) not in loss.detail.replace(str(b), "")


def test_a_resumed_runs_steps_logged_twice_must_log_the_same_loss(tmp_path, capsys):
    losses = {s: 1.0 / s for s in range(2, 9, 2)}
    resumed = _run_folder(tmp_path, "resumed", 8, losses=losses)
    log = resumed / "train" / "scalars" / "policy" / "loss.csv"
    log.write_text(log.read_text() + "6,0.16666666666666666\n8,0.125\n")  # resumed from step 4
    other = _run_folder(tmp_path, "other", 8, losses=losses)
    checks = compare_runs(other, resumed)
    assert _status(checks)["resumed loss of run B"] == "same"
    assert "resumed loss of run A" not in _status(checks)
    assert "2 step(s), 6-8: each logged the same value again" in next(
        c.detail for c in checks if c.name == "resumed loss of run B")

    log.write_text(log.read_text() + "8,0.5\n")  # a third pass that did not reproduce the first
    checks = compare_runs(resumed, other)
    resumed_check = next(c for c in checks if c.name == "resumed loss of run A")
    assert resumed_check.status == "differs"
    assert "1 logged different values after a resume, first step 8: [0.125, 0.125, 0.5]" in resumed_check.detail
    assert _status(checks)["training loss"] == "differs"  # the last value logged counts for the run
    assert compare_runs_main([str(resumed), str(other)]) == 1


def test_a_loss_row_still_being_written_is_left_out_and_a_malformed_one_is_named(tmp_path, capsys):
    a = _run_folder(tmp_path, "a", 8)
    b = _run_folder(tmp_path, "b", 8)
    log = b / "train" / "scalars" / "policy" / "loss.csv"
    log.write_text(log.read_text() + "10,0.0")  # training still writing step 10's row
    assert "equal at all 4 shared logged steps" in next(c.detail for c in compare_runs(a, b) if c.name == "training loss")
    log.write_text("2,0.5\nstep,loss\n4,0.25\n")
    assert compare_runs_main([str(a), str(b)]) == 2
    assert f"{log}: expected rows 'step,value', got 'step,loss'" in capsys.readouterr().err
