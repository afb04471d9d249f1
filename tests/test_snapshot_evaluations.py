"""EMA snapshots are evaluated one at a time, beside training on an accelerator and in turn with
it on the CPU, and a run that stops early keeps the evaluations of the snapshots it got past."""

import json
import threading

import pytest

from gap_rl import experiment
from gap_rl.experiment import SnapshotEvaluations


def test_an_evaluation_runs_while_the_caller_goes_on_and_results_come_in_step_order():
    release, calls = threading.Event(), []

    def evaluate(step):
        release.wait(timeout=30)
        calls.append(step)
        return {"step": step}

    with SnapshotEvaluations(evaluate) as snapshots:
        snapshots.submit(2)  # returns while the evaluation waits
        assert calls == []
        release.set()
        # 4 was never submitted (kept before a restart): evaluated now, after 2
        assert snapshots.results([2, 4]) == [{"step": 2}, {"step": 4}]
    assert calls == [2, 4]


def test_leaving_the_block_on_an_error_waits_for_the_evaluation_in_flight():
    started, finished = threading.Event(), []

    def evaluate(step):
        started.set()
        threading.Event().wait(0.3)
        finished.append(step)
        return {}

    with pytest.raises(KeyboardInterrupt):
        with SnapshotEvaluations(evaluate) as snapshots:
            snapshots.submit(6)
            started.wait(timeout=30)
            raise KeyboardInterrupt  # training stopped
    assert finished == [6]


def test_a_failed_evaluation_is_named_by_its_step():
    def evaluate(step):
        if step == 4:
            raise ValueError("simulator crashed")
        return {}

    with SnapshotEvaluations(evaluate) as snapshots:
        snapshots.submit(2)
        snapshots.submit(4)
        with pytest.raises(RuntimeError, match="step-4 snapshot failed: simulator crashed"):
            snapshots.results([2, 4])


def test_without_background_an_evaluation_runs_to_its_end_in_the_callers_thread():
    callers = []

    def evaluate(step):
        callers.append((step, threading.get_ident()))
        if step == 4:
            raise ValueError("simulator crashed")
        return {"step": step}

    with SnapshotEvaluations(evaluate, background=False) as snapshots:
        snapshots.submit(2)
        assert callers == [(2, threading.get_ident())]  # done before submit returned
        with pytest.raises(RuntimeError, match="step-4 snapshot failed: simulator crashed"):
            snapshots.submit(4)  # at once, not at the next snapshot
        assert snapshots.results([2]) == [{"step": 2}]


@pytest.mark.slow
@pytest.mark.usefixtures("quiet_random_init")
def test_a_run_stopped_after_a_snapshot_keeps_its_evaluation(tmp_path, monkeypatch):
    """Training is cut off at step 3 of 4, after the step-2 snapshot: its evaluation lands anyway,
    the same record a finished run's curve reads."""
    from gap_rl.loops import train_policy as train_module
    from test_run_experiment import CONFIG
    from test_cli import write_demos

    real_fit = train_module.fit

    def fit_cut_off(*args, **kwargs):
        real_fit(*args, **{**kwargs, "stop_after": 3})
        raise RuntimeError("cut off at step 3")

    monkeypatch.setattr(train_module, "fit", fit_cut_off)
    backgrounds = []

    class Recorded(SnapshotEvaluations):
        def __init__(self, evaluate, *, background=True):
            backgrounds.append(background)
            super().__init__(evaluate, background=background)

    monkeypatch.setattr(experiment, "SnapshotEvaluations", Recorded)
    target = experiment.shared_artifacts(experiment.with_defaults(CONFIG))[0]
    demo_file = experiment.artifact_path(target, tmp_path / "shared")
    demo_file.parent.mkdir(parents=True)
    write_demos(demo_file, n=3)

    with pytest.raises(RuntimeError, match="cut off at step 3"):
        experiment.run_experiment(CONFIG, tmp_path / "run", tmp_path / "shared")

    assert backgrounds == [False]  # training on the CPU: the evaluation takes its turn
    record = json.loads((tmp_path / "run" / "eval_step_0000002.json").read_text())
    assert record["episodes"] == 1 and 0 <= record["successes"] <= 1
    assert not (tmp_path / "run" / "eval.json").exists()
    snapshot_meta = json.loads((tmp_path / "run" / "snapshots" / "policy_0000002" / "policy.json").read_text())
    assert snapshot_meta["snapshot_step"] == 2 and snapshot_meta["method"] == "ss"
