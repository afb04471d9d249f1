"""Grid runner: expansion, ids, planning, skip/resume, failures, CLI, launchers.

Everything runs against fake experiment functions defined here (no simulator, no
torch work): the fake run "trains" a deterministic accumulator with a checkpoint per
step, so a killed run can resume and must end with the same metrics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
import yaml
from tqdm import tqdm

from gap_rl.atomic import atomic_write_json
from gap_rl.grid import launchers
from gap_rl.grid.api import ExperimentAPI, real_api, real_api_available
from gap_rl.grid.launchers import InlineLauncher, ProcessLauncher, make_launcher
from gap_rl.grid.runner import (artifacts_to_build, execute_plan, format_plan, make_plan, prepare_runs, run_progress,
                              run_status,
                                 training_speed)
from gap_rl.grid.plumbing import plumbing_grid
from gap_rl.grid.spec import GridError, expand_grid, filter_runs, keys_no_run_sets, load_grid, parse_filters, run_id

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

# ---------------------------------------------------------------- fakes


@dataclass(frozen=True)
class FakeArtifact:
    kind: str
    key: str
    config: dict
    depends: tuple = ()


FAKE_METHODS = {"e2e", "ss", "afa", "gap", "avgpool", "policy_pretrain"}


def fake_validate(cfg):
    for key in ("task", "method", "backbone", "num_demos", "seed"):
        if key not in cfg:
            raise ValueError(f"{key}: missing")
    if cfg["method"] not in FAKE_METHODS:
        raise ValueError(f"method: unknown method {cfg['method']!r}")
    total = cfg.get("data", {}).get("total_demos", 50)
    if cfg["num_demos"] > total:
        raise ValueError(f"num_demos: {cfg['num_demos']} > data.total_demos={total}")


def fake_artifacts(cfg):
    demos = FakeArtifact("demos", f"demos-{cfg['task']}-{cfg['data']['total_demos']}",
                         {"task": cfg["task"], "n": cfg["data"]["total_demos"]})
    arts = [demos]
    if cfg["method"] == "gap":
        p = cfg["proxy"]
        pdemos = FakeArtifact("demos", f"demos-{p['task']}-{p['num_demos']}", {"task": p["task"], "n": p["num_demos"]})
        terms = "+".join(p["terms"])
        adapter = FakeArtifact("gap_adapter", f"adapter-{p['task']}-{terms}-{cfg['backbone']}",
                               {"proxy": p, "backbone": cfg["backbone"], "fail": bool(p.get("fail"))},
                               (pdemos.key,))
        arts = [adapter, pdemos, demos]  # deliberately not in build order
    return arts


def fake_build(art, shared_dir):
    out = Path(shared_dir) / art.key
    if (out / "done").exists():
        return out
    for dep in art.depends:
        if not (Path(shared_dir) / dep / "done").exists():
            raise RuntimeError(f"dependency {dep} not built before {art.key}")
    if art.config.get("fail"):
        raise RuntimeError(f"simulated build failure of {art.key}")
    out.mkdir(parents=True, exist_ok=True)
    with open(Path(shared_dir) / "_builds.log", "a") as f:
        f.write(art.key + "\n")
    (out / "done").write_text("ok")
    return out


def _mix(acc: int, x: int) -> int:
    return (acc * 1103515245 + x * 12345 + 7) % 2147483647


def fake_run(cfg, run_dir, shared_dir):
    for art in fake_artifacts(cfg):
        if not (Path(shared_dir) / art.key / "done").exists():
            raise RuntimeError(f"artefact {art.key} missing when the run started")
    fake = cfg.get("fake", {})
    if fake.get("fail"):
        raise ValueError("simulated training failure")
    if fake.get("stage_bar"):  # a stage's own progress bar, as fit() and evaluate() draw
        for _ in tqdm(range(3), desc="fake stage"):
            pass
    ckpt = Path(run_dir) / "ckpt.json"
    state = json.loads(ckpt.read_text()) if ckpt.exists() else {"step": 0, "acc": cfg["seed"] + 1}
    resumed_from = state["step"]
    sleep = float(os.environ.get("GAP_FAKE_STEP_SLEEP", "0"))
    for step in range(state["step"], cfg["train"]["steps"]):
        state = {"step": step + 1, "acc": _mix(state["acc"], step + cfg["num_demos"] + len(cfg["method"]))}
        atomic_write_json(ckpt, state)
        if sleep:
            time.sleep(sleep)
    episodes = cfg["eval"]["episodes"]
    successes = state["acc"] % (episodes + 1)
    return {
        "success_rate": successes / episodes,
        "successes": successes,
        "episodes": episodes,
        "param_counts": {"trainable": 1000 + len(cfg["method"]), "total": 5000},
        "provenance": {"pretrained": cfg.get("weights") is not None, "backbone": cfg["backbone"]},
        "timings": {"resumed_from_step": resumed_from},
        "keypoint_metrics": {"on_mask": (state["acc"] % 97) / 97},
    }


FAKE_API = ExperimentAPI(validate=fake_validate, artifacts=fake_artifacts, build=fake_build, run=fake_run,
                         name="fake")


def fake_offline_weights(cfgs):
    """``prepare`` on a machine that cannot fetch pretrained weights."""
    pretrained = sorted({c["backbone"] for c in cfgs if c.get("weights") == "pretrained"})
    if pretrained:
        raise FileNotFoundError(f"pretrained weights for {pretrained} are not available offline")


OFFLINE_API = ExperimentAPI(validate=fake_validate, artifacts=fake_artifacts, build=fake_build, run=fake_run,
                            name="fake offline", prepare=fake_offline_weights)


def smoke_like(**over) -> dict:
    grid = {
        "name": "fake_smoke",
        "base": {
            "task": "can", "method": "gap", "backbone": "resnet18", "weights": None, "num_demos": 2, "seed": 0,
            "proxy": {"task": "lift", "num_demos": 2, "steps": 3, "terms": ["center", "spread", "div"]},
            "data": {"image_size": 32, "total_demos": 4},
            "train": {"steps": 4, "checkpoint_every": 1},
            "eval": {"episodes": 4, "seed": 100},
        },
        "axes": {"method": ["gap", "ss"], "num_demos": [2, 4], "seed": [0, 1]},
    }
    grid.update(over)
    return grid


def write_grid(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / f"{data.get('name', 'g')}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def run_grid(grid_data, results_root: Path, launcher=None):
    grid = expand_grid(grid_data, grid_data["name"])
    plan = make_plan(grid, FAKE_API)
    summary = execute_plan(plan, FAKE_API, launcher or InlineLauncher(), results_root / grid.name,
                           results_root / "_shared", progress=False)
    return grid, summary


def metrics_of(results_dir: Path) -> dict:
    out = {}
    for p in sorted(results_dir.glob("*/result.json")):
        res = json.loads(p.read_text())
        m = dict(res["metrics"])
        m.pop("timings")
        out[res["run_id"]] = m
    return out


def builds(results_root: Path) -> list[str]:
    log = results_root / "_shared" / "_builds.log"
    return log.read_text().split() if log.exists() else []


def cli(*args, env_extra=None, timeout=60):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO / "src"), env.get("PYTHONPATH", "")])
    env.update(env_extra or {})
    return subprocess.run([sys.executable, str(REPO / "bench" / "run.py"), *args], capture_output=True,
                          text=True, env=env, timeout=timeout, cwd=REPO)


# ---------------------------------------------------------------- expansion and ids


def test_run_id_is_stable_and_config_sensitive():
    cfg = smoke_like()["base"]
    shuffled = dict(reversed(list(cfg.items())))
    assert run_id(cfg) == run_id(shuffled)
    assert run_id(cfg).startswith("can-gap-resnet18-n2-s0-")
    changed = json.loads(json.dumps(cfg))
    changed["train"]["steps"] = 5
    assert run_id(changed) != run_id(cfg)
    a = [r.id for r in expand_grid(smoke_like(), "x").runs]
    b = [r.id for r in expand_grid(smoke_like(), "x").runs]
    assert a == b and len(set(a)) == len(a) == 8


def test_expansion_axes_root_axis_include_exclude(tmp_path):
    (tmp_path / "parent.yaml").write_text(yaml.safe_dump({"base": {"task": "can", "seed": 0, "x": {"a": 1, "b": 2}},
                                                         "axes": {"seed": [0]}}))
    data = {
        "name": "g",
        "extends": ["parent"],
        "base": {"num_demos": 15, "x.b": 3, "backbone": "vc1", "method": "ss"},
        "axes": {
            "_row": [{"method": "ss", "backbone": "r3m"}, {"method": "afa", "backbone": "vc1"}],
            "task": ["can", "square"],
            "x": [{"a": 10}],
        },
        "include": [{"method": "gap", "axes": {"seed": [0, 1]}}],
        "exclude": [{"method": "afa", "task": ["square", "tool_hang"]}],
    }
    grid = expand_grid(data, "g", source=write_grid(tmp_path, data))
    combos = sorted((r.config["method"], r.config["backbone"], r.config["task"], r.config["seed"]) for r in grid.runs)
    assert combos == [("afa", "vc1", "can", 0), ("gap", "vc1", "can", 0), ("gap", "vc1", "can", 1),
                      ("ss", "r3m", "can", 0), ("ss", "r3m", "square", 0)]
    ss = next(r for r in grid.runs if r.config["method"] == "ss")
    assert ss.config["x"] == {"a": 10, "b": 3}  # mapping axis values merge; dotted base keys too
    gap = next(r for r in grid.runs if r.config["method"] == "gap")
    assert gap.config["x"] == {"a": 1, "b": 3}  # include starts from base, not from the product


def test_a_grid_file_outside_the_repo_extends_a_shipped_grid_by_name(tmp_path):
    """A user's own grid file can build on `paper` or `smoke` without copying them."""
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"extends": ["smoke"], "axes": {"method": ["ss"], "seed": [3]}}))
    mine, smoke = load_grid(tmp_path / "mine.yaml"), load_grid("smoke")
    (run,) = mine.runs
    (smoke_ss,) = [r for r in smoke.runs if r.config["method"] == "ss"]
    assert run.config == {**smoke_ss.config, "seed": 3}
    (tmp_path / "typo.yaml").write_text(yaml.safe_dump({"extends": ["smokey"]}))
    with pytest.raises(GridError, match="extends: cannot find 'smokey'.*configs/grids/smokey"):
        load_grid(tmp_path / "typo.yaml")


@pytest.mark.parametrize(
    "data, key",
    [
        ({"name": "g", "base": {}, "axis": {}}, "axis"),
        ({"name": "g", "base": {"task": "can"}, "axes": {"seed": []}}, "seed"),
        ({"name": "g", "base": {"task": "can", "method": "ss", "backbone": "r3m", "num_demos": 1}}, "seed"),
        ({"name": "g", "base": {}, "axes": {"_row": [1, 2]}}, "_row"),
    ],
)
def test_malformed_grid_names_the_key(data, key):
    with pytest.raises(GridError, match=key):
        expand_grid(data, "g")


def test_only_filters():
    runs = expand_grid(smoke_like(), "x").runs
    assert len(filter_runs(runs, parse_filters(["method=gap"]))) == 4
    assert len(filter_runs(runs, parse_filters(["method=gap", "num_demos=2"]))) == 2
    assert len(filter_runs(runs, parse_filters(["num_demos=2", "num_demos=4", "seed=1"]))) == 4
    assert len(filter_runs(runs, parse_filters(["proxy.terms=[div,center,spread]"]))) == 8
    with pytest.raises(GridError, match="key=value"):
        parse_filters(["method"])


def test_only_keeps_the_runs_that_set_a_key_some_runs_leave_out():
    grid = smoke_like(axes={"seed": [0], "_arm": [{"proxy": {"delta_min": 0.05}}, {"method": "ss"}]})
    runs = expand_grid(grid, "x").runs
    kept = filter_runs(runs, parse_filters(["proxy.delta_min=0.05"]))
    assert [r.config["proxy"]["delta_min"] for r in kept] == [0.05]
    assert filter_runs(runs, parse_filters(["proxy.delta_min=0.15"])) == []  # the other run leaves it unset
    assert keys_no_run_sets(runs, parse_filters(["proxy.delta_min=0.15", "proxy.dmin=1"])) == ["proxy.dmin"]


# ---------------------------------------------------------------- execution


def test_full_run_then_rerun_does_nothing(tmp_path):
    grid, summary = run_grid(smoke_like(), tmp_path)
    assert summary["ran_ok"] == 8 and summary["failed"] == 0 and summary["skipped"] == 0
    # each shared artefact once, dependencies first
    assert builds(tmp_path) == ["demos-lift-2", "adapter-lift-center+spread+div-resnet18", "demos-can-4"]
    res = json.loads((tmp_path / "fake_smoke" / grid.runs[0].id / "result.json").read_text())
    for key in ("config", "config_hash", "metrics", "seeds", "versions", "provenance", "param_counts", "timings",
                "host", "git"):
        assert key in res
    assert res["versions"]["torch"] and res["versions"]["torchrl"] and res["versions"]["tensordict"]
    assert "gap_rl" in res["versions"] and "robosuite" in res["versions"] and "mani_skill" in res["versions"]
    assert res["seeds"] == {"seed": 0, "eval_seed": 100}
    first = metrics_of(tmp_path / "fake_smoke")

    _, again = run_grid(smoke_like(), tmp_path)
    assert again["ran_ok"] == 0 and again["skipped"] == 8 and again["artifacts_built"] == 0
    assert builds(tmp_path) == ["demos-lift-2", "adapter-lift-center+spread+div-resnet18", "demos-can-4"]
    assert metrics_of(tmp_path / "fake_smoke") == first


def test_result_with_other_config_hash_is_rerun(tmp_path):
    grid, _ = run_grid(smoke_like(), tmp_path)
    path = tmp_path / "fake_smoke" / grid.runs[0].id / "result.json"
    res = json.loads(path.read_text())
    res["config_hash"] = "0" * 64
    path.write_text(json.dumps(res))
    path.with_name("ckpt.json").unlink()
    assert run_status(grid.runs[0], tmp_path / "fake_smoke") == "partial"
    _, again = run_grid(smoke_like(), tmp_path)
    assert again["ran_ok"] == 1 and again["skipped"] == 7


def test_failing_run_is_recorded_and_others_finish(tmp_path):
    data = smoke_like(include=[{"method": "ss", "seed": 7, "fake": {"fail": True}}])
    grid, summary = run_grid(data, tmp_path)
    assert summary["ran_ok"] == 8 and summary["failed"] == 1
    bad = next(r for r in grid.runs if r.config.get("fake"))
    err = json.loads((tmp_path / "fake_smoke" / bad.id / "error.json").read_text())
    assert "simulated training failure" in err["error"] and "Traceback" in err["traceback"]
    assert err["attempts"] == 1 and err["config_hash"] == bad.hash
    assert not (tmp_path / "fake_smoke" / bad.id / "result.json").exists()
    _, again = run_grid(data, tmp_path)  # failed runs are retried
    assert again["failed"] == 1 and again["skipped"] == 8
    assert json.loads((tmp_path / "fake_smoke" / bad.id / "error.json").read_text())["attempts"] == 2


def test_failing_artifact_fails_only_its_dependants(tmp_path):
    data = smoke_like(include=[{"method": "gap", "proxy": {"task": "lift", "terms": ["div"], "fail": True}}])
    grid, summary = run_grid(data, tmp_path)
    assert summary["ran_ok"] == 8 and summary["failed"] == 1
    assert summary["artifacts_failed"] == ["adapter-lift-div-resnet18"]
    bad = next(r for r in grid.runs if r.config["proxy"].get("fail"))
    err = json.loads((tmp_path / "fake_smoke" / bad.id / "error.json").read_text())
    assert "adapter-lift-div-resnet18" in err["error"]
    assert list((tmp_path / "fake_smoke" / "_errors").glob("artifact-*.json"))


def test_bad_config_fails_before_anything_runs(tmp_path):
    data = smoke_like(include=[{"method": "ss", "num_demos": 9}])
    with pytest.raises(GridError, match="num_demos") as exc:
        make_plan(expand_grid(data, "fake_smoke"), FAKE_API)
    assert "1 of 9" in str(exc.value)
    grid_file = write_grid(tmp_path, data)
    out = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path / "r"))
    assert out.returncode == 2
    assert "num_demos" in out.stderr and "data.total_demos" in out.stderr
    assert not (tmp_path / "r").exists()  # nothing built, nothing run


def test_unknown_method_names_key(tmp_path):
    data = smoke_like(include=[{"method": "magic"}])
    with pytest.raises(GridError, match="method: unknown method 'magic'"):
        make_plan(expand_grid(data, "fake_smoke"), FAKE_API)


def test_dry_run_lists_runs_and_artifacts_in_build_order(tmp_path):
    grid_file = write_grid(tmp_path, smoke_like())
    out = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path / "r"),
              "--dry-run", "--only", "seed=0")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "4 run(s)" in text and "pending 4" in text
    assert "shared artefacts, in build order (3; demos 2, gap_adapter 1)" in text
    assert text.index("demos-lift-2") < text.index("adapter-lift-center+spread+div-resnet18")
    assert "(used by 2 run(s))" in text and "(used by 4 run(s))" in text
    assert text.count("[pending]") == 4
    assert not (tmp_path / "r").exists()


def test_dry_run_says_which_artefacts_only_finished_runs_need(tmp_path):
    """A grid rerun builds only what its unfinished runs need: the listing says which of the
    plan's artefacts it passes over, as execute_plan does."""
    grid = expand_grid(smoke_like(), "fake_smoke")
    plan = make_plan(grid, FAKE_API)
    (adapter,) = [a for a in plan.artifacts if a.kind == "gap_adapter"]
    (proxy_demos,) = adapter.depends
    finished = [r for r in plan.runs if proxy_demos in plan.needs[r.id]]
    assert 0 < len(finished) < len(plan.runs)
    results = tmp_path / grid.name
    for run in finished:
        (results / run.id).mkdir(parents=True)
        (results / run.id / "result.json").write_text(json.dumps({"config_hash": run.hash, "status": "ok"}))
    unfinished = [r for r in plan.runs if r not in finished]

    built = {a.key for a in artifacts_to_build(plan, unfinished)}
    text = format_plan(plan, results)

    assert adapter.key not in built and proxy_demos not in built
    assert built == {k for r in unfinished for k in plan.needs[r.id]}
    for art in plan.artifacts:
        (line,) = [row for row in text.splitlines() if f"] {art.key}  " in row]
        assert line.endswith("every run that needs it is done") == (art.key not in built), line
    summary = execute_plan(plan, FAKE_API, InlineLauncher(), results, tmp_path / "_shared", progress=False)
    assert summary["skipped"] == len(finished)
    assert not (tmp_path / "_shared" / proxy_demos).exists() and not (tmp_path / "_shared" / adapter.key).exists()


def test_dry_run_says_how_far_each_started_run_has_got(tmp_path):
    """A started run's line gives its last logged step of its schedule and what it evaluated;
    a loss row still being written is passed over."""
    data = smoke_like(base={**smoke_like()["base"], "train": {"steps": 16}})
    grid = expand_grid(data, "fake_smoke")
    training, stopped = [r for r in grid.runs if r.config["seed"] == 0][:2]
    results = tmp_path / "r" / grid.name
    for run, rows in ((training, "2,0.5\n4,0.25\n6,0.1"), (stopped, "2,0.5\n4,0.25\n4,0.25\n")):
        (results / run.id / "train" / "scalars" / "policy").mkdir(parents=True)
        (results / run.id / "train" / "scalars" / "policy" / "loss.csv").write_text(rows)
    (results / training.id / "eval_step_0000004.json").write_text("{}")
    (results / stopped.id / "error.json").write_text("{}")

    out = cli("--grid", str(write_grid(tmp_path, data)), "--api", "test_grid:FAKE_API",
              "--results-root", str(tmp_path / "r"), "--dry-run", "--only", "seed=0")

    assert out.returncode == 0, out.stderr
    assert f"[partial] {training.id}  (step 4 of 16; snapshots evaluated at 4)" in out.stdout
    assert f"[ failed] {stopped.id}  (step 4 of 16)" in out.stdout
    assert out.stdout.count("[pending]") == len([r for r in grid.runs if r.config["seed"] == 0]) - 2


def test_training_speed_is_read_from_the_latest_stretch_of_training():
    steady = [(s, 1000.0 + 20 * i) for i, s in enumerate(range(50, 550, 50))]
    assert training_speed(steady) == pytest.approx(2.5)
    assert training_speed(steady, window=2) == pytest.approx(2.5)
    # resumed from step 200: the steps logged again, at another speed, are the stretch that counts
    resumed = [(s, 1000.0 + 10 * i) for i, s in enumerate(range(50, 450, 50))]
    resumed += [(s, 9000.0 + 25 * i) for i, s in enumerate(range(250, 450, 50))]
    assert training_speed(resumed) == pytest.approx(2.0)
    # stopped at a checkpoint and resumed an hour later without repeating a step: the hour is no training
    paused = steady[:4] + [(250, steady[3][1] + 3600), (300, steady[3][1] + 3620), (350, steady[3][1] + 3640)]
    assert training_speed(paused) == pytest.approx(2.5)
    assert training_speed(paused[:5]) is None  # only the row after the pause in its stretch
    assert training_speed(steady[:1]) is None and training_speed([]) is None


def test_a_started_runs_progress_gives_its_speed_and_the_training_time_left(tmp_path):
    data = smoke_like(base={**smoke_like()["base"], "train": {"steps": 1000}})
    training, stopped, old = [r for r in expand_grid(data, "fake_smoke").runs if r.config["seed"] == 0][:3]
    now = 1_000_000.0
    for run, last_logged in ((training, now - 5), (stopped, now - 7200), (old, None)):
        scalars = tmp_path / run.id / "train" / "scalars" / "policy"
        scalars.mkdir(parents=True)
        (scalars / "loss.csv").write_text("".join(f"{s},0.5\n" for s in range(50, 450, 50)))
        if last_logged is not None:  # 50 steps every 25 s: 2 steps/s
            (scalars / "wall_time.csv").write_text(
                "".join(f"{s},{last_logged - 25 * (8 - i)}\n" for i, s in enumerate(range(50, 450, 50), 1)))

    assert run_progress(training, tmp_path, now=now) == "step 400 of 1,000; 2.0 steps/s, about 5 min of training left"
    assert run_progress(stopped, tmp_path, now=now) == "step 400 of 1,000; 2.0 steps/s until its last log, 2 h 0 min ago"
    assert run_progress(old, tmp_path, now=now) == "step 400 of 1,000"  # logged before wall times were
    (tmp_path / stopped.id / "train" / "scalars" / "policy" / "wall_time.csv").write_text("50,1.0\n100,late\n")
    assert "wall-time log unreadable" in run_progress(stopped, tmp_path, now=now)
    assert "expected rows 'step,value', got '100,late'" in run_progress(stopped, tmp_path, now=now)


def test_cli_full_run_writes_report_and_exit_code(tmp_path):
    data = smoke_like(include=[{"method": "ss", "seed": 7, "fake": {"fail": True}}])
    grid_file = write_grid(tmp_path, data)
    out = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path),
              "--no-progress")
    assert out.returncode == 1, out.stderr  # one run failed
    assert "8 run(s) finished, 0 skipped (already done), 1 failed" in out.stdout
    report = (tmp_path / "fake_smoke" / "report" / "report.md").read_text()
    assert "RANDOM INIT" in report and "## Failed runs" in report
    assert (tmp_path / "fake_smoke" / "report" / "plots" / "success_can.png").stat().st_size > 1000


@pytest.mark.parametrize("workers", ["1", "2"])
def test_no_progress_also_silences_the_runs_stage_bars(tmp_path, workers):
    grid_file = write_grid(tmp_path, smoke_like(axes={"method": ["ss"], "seed": [0, 1]},
                                                base={**smoke_like()["base"], "fake": {"stage_bar": True}}))
    common = ("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--workers", workers, "--no-report")
    loud = cli(*common, "--results-root", str(tmp_path / "loud"))
    quiet = cli(*common, "--results-root", str(tmp_path / "quiet"), "--no-progress")
    assert loud.returncode == 0 and quiet.returncode == 0, (loud.stderr, quiet.stderr)
    assert loud.stderr.count("fake stage") >= 2
    assert "fake stage" not in quiet.stderr and "fake_smoke" not in quiet.stderr


def test_killed_run_resumes_to_the_same_metrics(tmp_path):
    data = smoke_like(axes={"method": ["gap", "ss"], "seed": [0]})
    data["base"]["train"]["steps"] = 12
    grid_file = write_grid(tmp_path, data)
    # unbroken reference
    ref = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path / "ref"),
              "--no-report", "--no-progress")
    assert ref.returncode == 0, ref.stderr
    # slow run, killed with SIGKILL once the first run has a checkpoint part-way
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO / "src"), env.get("PYTHONPATH", "")])
    env["GAP_FAKE_STEP_SLEEP"] = "0.1"
    root = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(REPO / "bench" / "run.py"), "--grid", str(grid_file), "--api",
                             "test_grid:FAKE_API", "--results-root", str(root), "--no-report", "--no-progress"],
                            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 30
    try:
        while time.time() < deadline:
            ckpts = [json.loads(p.read_text()) for p in root.glob("fake_smoke/*/ckpt.json")]
            if any(3 <= c["step"] < 12 for c in ckpts):
                break
            time.sleep(0.02)
        else:
            pytest.fail("the slow run never wrote a checkpoint")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    results = list(root.glob("fake_smoke/*/result.json"))
    for p in results:  # whatever exists parses
        json.loads(p.read_text())
    assert len(results) < 2
    resumed = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(root),
                  "--no-report", "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert metrics_of(root / "fake_smoke") == metrics_of(tmp_path / "ref" / "fake_smoke")
    resumed_from = [json.loads(p.read_text())["timings"]["resumed_from_step"]
                    for p in root.glob("fake_smoke/*/result.json")]
    assert max(resumed_from) >= 3  # the killed run really continued from its checkpoint


def test_process_pool_launcher_matches_inline(tmp_path):
    _, inline = run_grid(smoke_like(), tmp_path / "a")
    _, pooled = run_grid(smoke_like(), tmp_path / "b", launcher=ProcessLauncher(2))
    assert pooled["ran_ok"] == inline["ran_ok"] == 8
    assert metrics_of(tmp_path / "a" / "fake_smoke") == metrics_of(tmp_path / "b" / "fake_smoke")
    assert sorted(builds(tmp_path / "b")) == sorted(builds(tmp_path / "a"))


def _worker_threads(launcher):
    handles = [launcher.submit(torch.get_num_threads), launcher.submit(os.getenv, "OMP_NUM_THREADS")]
    got = dict(launcher.wait(handles))
    while len(got) < 2:
        got.update(launcher.wait([h for h in handles if h not in got]))
    launcher.close()
    return got[handles[0]], got[handles[1]]


def test_process_launcher_splits_the_cores_between_its_workers(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(launchers, "available_cores", lambda: 6)
    launcher = ProcessLauncher(2)
    assert launcher.threads == 3
    # inside the worker: torch's pool and the environment its evaluation subprocesses inherit
    assert _worker_threads(launcher) == (3, "3")
    monkeypatch.setattr(launchers, "available_cores", lambda: 2)
    assert launchers.threads_per_worker(4) == 1


def test_process_launcher_takes_omp_num_threads_when_set(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert _worker_threads(ProcessLauncher(3)) == (2, "2")
    monkeypatch.setenv("OMP_NUM_THREADS", "two")
    with pytest.raises(ValueError, match="OMP_NUM_THREADS='two'"):
        ProcessLauncher(2)


def test_make_launcher_choices():
    assert isinstance(make_launcher("local"), InlineLauncher)
    with pytest.raises(ValueError, match="launcher"):
        make_launcher("slurm")


def _ray_or_skip():
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.skip("ray is not installed in this environment (add 'ray' to the dev extras to run this test)")
    return ray


def test_ray_launcher_unavailable_message(tmp_path):
    try:
        import ray  # noqa: F401
        pytest.skip("ray is installed; the missing-ray message is not reachable")
    except ImportError:
        pass
    grid_file = write_grid(tmp_path, smoke_like())
    out = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path / "r"),
              "--launcher", "ray")
    assert out.returncode == 2 and "ray" in out.stderr and "not installed" in out.stderr


@pytest.mark.slow
def test_ray_launcher_local_instance(tmp_path):
    ray = _ray_or_skip()
    from gap_rl.grid.launchers import RayLauncher

    # the fake API lives in this test module: let the Ray workers import it
    tests_dir = str(Path(__file__).resolve().parent)
    path = os.pathsep.join(p for p in (tests_dir, os.environ.get("PYTHONPATH", "")) if p)
    ray.init(num_cpus=1, include_dashboard=False, runtime_env={"env_vars": {"PYTHONPATH": path}})
    try:
        _, summary = run_grid(smoke_like(axes={"method": ["gap", "ss"], "seed": [0]}), tmp_path / "ray",
                              launcher=RayLauncher(address=None))
        _, ref = run_grid(smoke_like(axes={"method": ["gap", "ss"], "seed": [0]}), tmp_path / "ref")
    finally:
        ray.shutdown()
    assert summary["ran_ok"] == 2 and summary["failed"] == 0
    assert metrics_of(tmp_path / "ray" / "fake_smoke") == metrics_of(tmp_path / "ref" / "fake_smoke")


# ---------------------------------------------------------------- the shipped grids


SHIPPED = {"default": 6, "default_8seeds": 16, "default_15demos": 26, "default_afa": 15, "default_afa30": 15, "default_afa_narrow": 20, "curve": 2, "square_curve": 2, "square_5seeds": 10, "tool_hang_curve": 2, "tool_hang_16k": 2, "tool_hang_16k_3seeds": 6, "smoke": 2,
           "stack_cube": 6, "stack_cube_curve": 2, "stack_cube_ee_curve": 2, "stack_cube_ee_100": 4, "stack_cube_ee_128": 2, "stack_cube_ee_proxy": 4, "stack_cube_ee_proxy_4k": 1, "stack_cube_ee_scenes": 3, "stack_cube_ee_scenes_3seeds": 6, "stack_cube_ee_scenes_5seeds": 10, "stack_cube_ee_scenes_16k": 2, "stack_cube_ee_scenes_place_sphere": 6, "stack_cube_ee_scenes_50demos": 20, "stack_cube_ee_scenes_loss": 15, "stack_cube_ee_scenes_dmin": 6, "stack_cube_ee_scenes_afa": 15, "paper": 288, "square_100": 9, "loss_ablation": 21,
           "proxy_ablation": 72, "pretrain_ablation": 15, "backbone_ablation": 78,
           "default_e2e": 15, "default_e2e84": 15, "default_scenes": 15, "square_scenes": 15,
           "square_scenes_cover": 20, "gpu_cell": 1}


def test_every_grid_file_is_among_the_shipped_grids_checked_here():
    assert {p.stem for p in (REPO / "configs" / "grids").glob("*.yaml")} == set(SHIPPED)


@pytest.mark.parametrize("name, count", sorted(SHIPPED.items()))
def test_shipped_grids_expand(name, count):
    grid = load_grid(name)
    assert len(grid.runs) == count
    assert len({r.id for r in grid.runs}) == count


def test_default_8seeds_reuses_the_default_grids_runs():
    default, more = load_grid("default"), load_grid("default_8seeds")
    assert more.name == default.name  # the same results folder
    assert {r.id for r in default.runs} < {r.id for r in more.runs}
    assert sorted({r.config["seed"] for r in more.runs}) == list(range(8))


def test_default_15demos_differs_from_the_8_seeds_only_in_num_demos():
    eight, both = load_grid("default_8seeds"), load_grid("default_15demos")
    assert both.name == eight.name
    assert {r.id for r in eight.runs} < {r.id for r in both.runs}
    by_key = {(r.config["method"], r.config["seed"]): r.config for r in eight.runs}
    fifteen = [r.config for r in both.runs if r.config["num_demos"] == 15]
    assert sorted({(c["method"], c["seed"]) for c in fifteen}) == sorted(
        (m, s) for m in ("gap", "ss") for s in range(5))
    for c in fifteen:
        # same demo file, proxy, adapter and evaluation episodes: only the demo count moves
        assert {**c, "num_demos": 30} == by_key[(c["method"], c["seed"])]


def test_default_afa_adds_afa_to_the_15_demo_runs():
    fifteen = {r.id for r in load_grid("default_15demos").runs if r.config["num_demos"] == 15}
    afa = load_grid("default_afa")
    assert afa.name == "default"  # the same results folder: GAP and SS are reused
    assert {r.id for r in afa.runs if r.config["method"] != "afa"} == fifteen
    assert {r.config["seed"] for r in afa.runs if r.config["method"] == "afa"} == set(range(5))


def test_weights_that_cannot_be_fetched_stop_the_grid_before_anything_is_built(tmp_path):
    data = smoke_like(base={**smoke_like()["base"], "weights": "pretrained"})
    out = cli("--grid", str(write_grid(tmp_path, data)), "--api", "test_grid:OFFLINE_API",
              "--results-root", str(tmp_path / "r"), "--no-report", "--no-progress")
    assert out.returncode == 2
    assert ("error: grid 'fake_smoke': pretrained weights for ['resnet18'] are not available offline; "
            "nothing was built or run") in out.stderr
    assert not (tmp_path / "r" / "_shared").exists()
    assert not list((tmp_path / "r").glob("fake_smoke/*/result.json"))
    # random-init runs need nothing from outside: the same API runs them
    ok = cli("--grid", str(write_grid(tmp_path, smoke_like())), "--api", "test_grid:OFFLINE_API",
             "--results-root", str(tmp_path / "r"), "--no-report", "--no-progress")
    assert ok.returncode == 0, ok.stderr


def test_prepare_is_asked_only_for_the_unfinished_runs(tmp_path):
    asked = []
    api = ExperimentAPI(validate=fake_validate, artifacts=fake_artifacts, build=fake_build, run=fake_run,
                        prepare=asked.append)
    data = smoke_like()
    grid, _ = run_grid(data, tmp_path)
    plan = make_plan(grid, api)
    prepare_runs(plan, api, tmp_path / grid.name)
    assert asked == []  # every run is done
    (done,) = [r for r in grid.runs if r.config["seed"] == 0 and r.config["method"] == "gap"
               and r.config["num_demos"] == 2]
    (tmp_path / grid.name / done.id / "result.json").unlink()
    prepare_runs(plan, api, tmp_path / grid.name)
    assert asked == [[done.config]]


def test_default_e2e_adds_end_to_end_lite0_to_the_15_demo_runs():
    fifteen = {r.id: r.config for r in load_grid("default_15demos").runs if r.config["num_demos"] == 15}
    e2e = load_grid("default_e2e")
    assert e2e.name == "default"  # the same results folder: GAP and SS are reused
    assert {r.id for r in e2e.runs if r.config["method"] != "e2e"} == set(fifteen)
    new = [r.config for r in e2e.runs if r.config["method"] == "e2e"]
    assert sorted(c["seed"] for c in new) == list(range(5))
    gap = next(c for c in fifteen.values() if c["method"] == "gap" and c["seed"] == 0)
    # only the method differs from the GAP arm: same backbone (pretrained Lite0), demos, budget, episodes
    assert {**new[0], "method": "gap"} == {**gap, "seed": new[0]["seed"]}


def test_default_e2e84_is_default_e2e_with_the_trained_backbone_at_the_frames_own_size():
    fifteen = {r.id for r in load_grid("default_15demos").runs if r.config["num_demos"] == 15}
    at168 = {r.config["seed"]: r.config for r in load_grid("default_e2e").runs if r.config["method"] == "e2e"}
    grid = load_grid("default_e2e84")
    assert grid.name == "default" and {r.id for r in grid.runs if r.config["method"] != "e2e"} == fifteen
    new = [r.config for r in grid.runs if r.config["method"] == "e2e"]
    assert sorted(c["seed"] for c in new) == list(range(5))
    for cfg in new:
        assert cfg["backbone_kwargs"] == {**at168[cfg["seed"]]["backbone_kwargs"], "input_size": cfg["data"]["image_size"]}
        assert {**cfg, "backbone_kwargs": at168[cfg["seed"]]["backbone_kwargs"]} == at168[cfg["seed"]]


def test_default_afa30_is_default_afa_at_30_demos_beside_the_8_seed_runs():
    afa15, afa30 = load_grid("default_afa"), load_grid("default_afa30")
    assert afa30.name == "default"
    eight = {r.id for r in load_grid("default_8seeds").runs}
    assert {r.id for r in afa30.runs if r.config["method"] != "afa"} < eight  # GAP and SS are reused
    by_key = {(r.config["method"], r.config["seed"]): r.config for r in afa15.runs}
    for r in afa30.runs:
        assert {**r.config, "num_demos": 15} == by_key[(r.config["method"], r.config["seed"])]


def test_default_afa_narrow_adds_a_32_wide_afa_to_default_afas_runs():
    """Its GAP, SS and AFA runs are default_afa's (same ids: measured there); the new arm is
    that AFA with the keypoint adapters' conditioning width, nothing else changed."""
    afa15 = {r.id: r.config for r in load_grid("default_afa").runs}
    narrow = load_grid("default_afa_narrow")
    assert narrow.name == "default"
    new = [r.config for r in narrow.runs if r.id not in afa15]
    assert set(afa15) < {r.id for r in narrow.runs}
    assert sorted(c["seed"] for c in new) == list(range(5))
    wide = {c["seed"]: c for c in afa15.values() if c["method"] == "afa"}
    keypoints = next(c for c in afa15.values() if c["method"] == "gap")["adapter"]["num_keypoints"]
    for c in new:
        assert c["adapter"]["out_dim"] == 2 * keypoints
        assert {**c, "adapter": wide[c["seed"]]["adapter"]} == wide[c["seed"]]


@pytest.mark.parametrize("grid_name, task", [("square_curve", "square"), ("tool_hang_curve", "tool_hang")])
def test_task_curve_is_the_can_curve_on_another_task(grid_name, task):
    can = {r.config["method"]: r.config for r in load_grid("curve").runs}
    other = load_grid(grid_name)
    assert other.name == grid_name  # its own results folder
    assert sorted(r.config["method"] for r in other.runs) == sorted(can)
    for r in other.runs:
        assert r.config["task"] == task
        assert {**r.config, "task": "can"} == can[r.config["method"]]


def test_square_5seeds_reuses_the_square_curve_runs_and_adds_seeds():
    curve, more = load_grid("square_curve"), load_grid("square_5seeds")
    assert more.name == curve.name  # one results folder: seed 0 is reused
    assert {r.id for r in curve.runs} < {r.id for r in more.runs}
    by_method = {r.config["method"]: r.config for r in curve.runs}
    assert sorted((r.config["method"], r.config["seed"]) for r in more.runs) == sorted(
        (m, s) for m in by_method for s in range(5))
    for r in more.runs:  # only the training seed moves
        assert {**r.config, "seed": 0} == by_method[r.config["method"]]


def test_stack_cube_ee_100_is_the_ee_curve_plus_100_demo_runs():
    curve = load_grid("stack_cube_ee_curve")
    ref = {r.config["method"]: r.config for r in curve.runs}
    both = load_grid("stack_cube_ee_100")
    assert both.name == curve.name  # one results folder, one report for both demo counts
    assert {r.id for r in curve.runs} < {r.id for r in both.runs}
    more = [r.config for r in both.runs if r.config["num_demos"] == 100]
    assert sorted(c["method"] for c in more) == sorted(ref)
    for c in more:
        base = ref[c["method"]]
        assert c["data"]["total_demos"] == 100  # its own 100-demo file
        assert {**c, "num_demos": 30, "data": base["data"]} == base


def test_stack_cube_ee_proxy_adds_gap_arms_with_other_proxies_to_the_100_demo_runs():
    """Its SS and Lift-GAP runs are stack_cube_ee_100's (same ids: already measured there);
    the new arms are GAP pre-trained on PlaceSphere and on StackCube's own demo scenes,
    otherwise the Lift-GAP run's config."""
    hundred = {r.id: r.config for r in load_grid("stack_cube_ee_100").runs if r.config["num_demos"] == 100}
    runs = {r.id: r.config for r in load_grid("stack_cube_ee_proxy").runs}
    reused = set(runs) & set(hundred)
    assert sorted(runs[i]["method"] for i in reused) == ["gap", "ss"]
    (lift,) = [c for i, c in runs.items() if i in reused and c["method"] == "gap"]
    new = {c["proxy"]["task"]: c for i, c in runs.items() if i not in reused}
    assert lift["proxy"]["task"] == "lift" and sorted(new) == ["place_sphere", "stack_cube_ee"]
    assert new["place_sphere"]["proxy"]["entities"] == ["robot", "sphere"]
    assert new["stack_cube_ee"]["proxy"]["entities"] == ["cubeA", "cubeB"]
    strip = lambda c: {**c, "proxy": {k: v for k, v in c["proxy"].items() if k not in ("task", "entities")}}
    assert all(strip(c) == strip(lift) for c in new.values())


def test_stack_cube_ee_proxy_4k_is_the_stack_cube_arm_cut_at_4k_steps():
    (short,) = load_grid("stack_cube_ee_proxy_4k").runs
    (full,) = [r for r in load_grid("stack_cube_ee_proxy").runs if r.config["proxy"]["task"] == "stack_cube_ee"]
    assert load_grid("stack_cube_ee_proxy_4k").name == "stack_cube_ee_proxy"  # one results folder
    assert short.config["train"]["steps"] == 4000 and short.config["train"]["snapshot_at"] == [2000]
    assert short.config["train"]["schedule_steps"] == full.config["train"]["schedule_steps"] == 16000
    train = {k: v for k, v in full.config["train"].items() if k not in ("steps", "snapshot_at")}
    assert {k: v for k, v in short.config["train"].items() if k not in ("steps", "snapshot_at")} == train
    assert {**short.config, "train": full.config["train"]} == full.config


def test_stack_cube_ee_scenes_is_the_stack_cube_proxy_arm_on_reset_scenes_fine_tuned_and_frozen():
    (demo_frames,) = [r.config for r in load_grid("stack_cube_ee_proxy").runs
                      if r.config["proxy"]["task"] == "stack_cube_ee"]
    runs = {r.config["method"]: r.config for r in load_grid("stack_cube_ee_scenes").runs}
    assert sorted(runs) == ["gap", "gap_frozen", "ss"]
    ss = runs.pop("ss")  # the base's proxy (unused by ss), otherwise the GAP arms' settings
    assert {**ss, "proxy": None} == {**demo_frames, "method": "ss", "proxy": None,
                                     "train": {**demo_frames["train"], "snapshot_at": [4000]}}
    for cfg in runs.values():
        assert cfg["proxy"] == {**demo_frames["proxy"], "frames": "resets", "num_demos": 2000}
        assert cfg["train"] == {**demo_frames["train"], "snapshot_at": [4000]}
    assert {**runs["gap"], "proxy": demo_frames["proxy"], "train": demo_frames["train"]} == demo_frames
    assert {**runs["gap_frozen"], "method": "gap"} == runs["gap"]


@pytest.mark.parametrize("grid, reference, seeds", [
    ("stack_cube_ee_scenes_3seeds", "stack_cube_ee_scenes", [0, 1, 2]),
    ("stack_cube_ee_scenes_5seeds", "stack_cube_ee_scenes_3seeds", [0, 1, 2, 3, 4]),
])
def test_stack_cube_ee_scenes_seed_grids_add_seeds_to_the_gap_and_ss_runs(grid, reference, seeds):
    ref, more = load_grid(reference), load_grid(grid)
    assert more.name == ref.name  # the same results folder: the reference's seeds are not trained again
    reused = {r.id: r.config for r in ref.runs if r.config["method"] in ("gap", "ss")}
    assert {r.id: r.config for r in more.runs if r.id in reused} == reused
    assert {r.config["seed"] for r in more.runs if r.id not in reused}.isdisjoint(
        {c["seed"] for c in reused.values()})
    by_seed = {}
    for r in more.runs:  # seed by seed, so that a cut-off run leaves whole GAP/SS pairs
        by_seed.setdefault(r.config["seed"], []).append(r.config["method"])
    assert list(by_seed.items()) == [(s, ["gap", "ss"]) for s in seeds]


def test_the_place_sphere_scenes_arm_differs_from_gap_on_stack_cube_scenes_only_in_the_proxy_task():
    reference = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_5seeds").runs if r.config["seed"] in (0, 1)}
    grid = load_grid("stack_cube_ee_scenes_place_sphere")
    assert grid.name == "stack_cube_ee_scenes"  # one results folder: the reference runs are reused
    new = [r.config for r in grid.runs if r.id not in reference]
    assert {r.id: r.config for r in grid.runs if r.id in reference} == reference
    assert sorted(c["seed"] for c in new) == [0, 1]
    for cfg in new:
        own = next(c for c in reference.values() if c["method"] == "gap" and c["seed"] == cfg["seed"])
        assert cfg["proxy"] == {**own["proxy"], "task": "place_sphere", "entities": ["robot", "sphere"]}
        assert {**cfg, "proxy": own["proxy"]} == own


def test_stack_cube_ee_scenes_50demos_is_the_5seeds_grid_on_the_first_50_demos():
    reference = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_5seeds").runs}
    runs = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_50demos").runs}
    assert {i: c for i, c in runs.items() if i in reference} == reference  # the 100-demo column, reused
    new = [c for i, c in runs.items() if i not in reference]
    assert [(c["seed"], c["method"]) for c in new] == [(s, m) for s in range(5) for m in ("gap", "ss")]
    for cfg in new:
        assert cfg["num_demos"] == 50 and cfg["data"]["total_demos"] == 100  # a subset of the same demo file
        own = next(c for c in reference.values() if (c["method"], c["seed"]) == (cfg["method"], cfg["seed"]))
        assert {**cfg, "num_demos": 100} == own


def test_stack_cube_ee_scenes_loss_drops_one_gap_term_from_the_5seeds_grids_gap_runs():
    reference = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_5seeds").runs
                 if r.config["method"] == "gap"}
    runs = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_loss").runs}
    assert {i: c for i, c in runs.items() if i in reference} == reference  # the full loss's runs, reused
    new = [c for i, c in runs.items() if i not in reference]
    assert [(c["seed"], c["proxy"]["terms"]) for c in new] == [
        (s, t) for s in range(5) for t in (["center", "spread"], ["center", "div"])]
    for cfg in new:
        own = next(c for c in reference.values() if c["seed"] == cfg["seed"])
        assert own["proxy"]["terms"] == ["center", "spread", "div"]
        assert {**cfg, "proxy": {**cfg["proxy"], "terms": own["proxy"]["terms"]}} == own


def test_stack_cube_ee_scenes_dmin_moves_only_delta_min_from_the_5seeds_grids_gap_runs():
    reference = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_5seeds").runs
                 if r.config["method"] == "gap" and r.config["seed"] < 3}
    runs = {r.id: r.config for r in load_grid("stack_cube_ee_scenes_dmin").runs}
    assert {i: c for i, c in runs.items() if i in reference} == reference  # delta_min 0.15: reused
    new = [c for i, c in runs.items() if i not in reference]
    assert sorted(c["seed"] for c in new) == [0, 1, 2]
    for cfg in new:
        own = next(c for c in reference.values() if c["seed"] == cfg["seed"])
        assert "delta_min" not in own["proxy"] and cfg["proxy"]["delta_min"] == 0.05
        assert {**cfg, "proxy": {k: v for k, v in cfg["proxy"].items() if k != "delta_min"}} == own


def test_stack_cube_ee_scenes_afa_adds_afa_to_the_5seeds_grids_runs_in_the_same_folder():
    reference = load_grid("stack_cube_ee_scenes_5seeds")
    grid = load_grid("stack_cube_ee_scenes_afa")
    assert grid.name == reference.name  # one results folder: the GAP and SS runs count as done
    reused = {r.id: r.config for r in reference.runs}
    runs = {r.id: r.config for r in grid.runs}
    assert {i: c for i, c in runs.items() if i in reused} == reused
    new = [c for i, c in runs.items() if i not in reused]
    assert sorted(c["seed"] for c in new) == [0, 1, 2, 3, 4]
    for cfg in new:
        ss = next(c for c in reused.values() if (c["method"], c["seed"]) == ("ss", cfg["seed"]))
        assert cfg["method"] == "afa" and {**cfg, "method": "ss"} == ss


def test_stack_cube_ee_scenes_16k_is_seed_0_of_the_3seeds_grid_through_the_whole_schedule():
    ref = {r.config["method"]: r.config for r in load_grid("stack_cube_ee_scenes_3seeds").runs
           if r.config["seed"] == 0}
    runs = {r.config["method"]: r.config for r in load_grid("stack_cube_ee_scenes_16k").runs}
    assert sorted(runs) == ["gap", "ss"]
    for method, cfg in runs.items():
        train = cfg["train"]
        assert train["steps"] == train["schedule_steps"] == 16000 and train["snapshot_at"] == [4000, 8000, 12000]
        assert {**cfg, "train": ref[method]["train"]} == ref[method]
        assert {**train, "steps": 8000, "snapshot_at": [4000]} == ref[method]["train"]


def test_tool_hang_16k_is_the_tool_hang_curve_through_the_whole_schedule():
    ref = {r.config["method"]: r.config for r in load_grid("tool_hang_curve").runs}
    grid = load_grid("tool_hang_16k")
    runs = {r.config["method"]: r.config for r in grid.runs}
    assert grid.name == "tool_hang_16k" and sorted(runs) == ["gap", "ss"]
    for method, cfg in runs.items():
        train = cfg["train"]
        assert train["steps"] == train["schedule_steps"] == 16000 and train["snapshot_at"] == [4000, 8000, 12000]
        assert {**cfg, "train": ref[method]["train"]} == ref[method]
        assert {**train, "steps": 8000, "snapshot_at": [2000, 4000, 6000]} == ref[method]["train"]


def test_tool_hang_16k_3seeds_reuses_the_16k_runs_and_adds_seeds_pair_by_pair():
    sixteen, more = load_grid("tool_hang_16k"), load_grid("tool_hang_16k_3seeds")
    assert more.name == sixteen.name  # one results folder: seed 0 is reused
    assert {r.id for r in sixteen.runs} < {r.id for r in more.runs}
    by_method = {r.config["method"]: r.config for r in sixteen.runs}
    assert [(r.config["seed"], r.config["method"]) for r in more.runs] == [
        (s, m) for s in (0, 1, 2) for m in ("gap", "ss")]
    for run in more.runs:
        assert {**run.config, "seed": 0} == by_method[run.config["method"]]


@pytest.mark.parametrize("grid, reference, moved", [
    ("stack_cube", "default", {"task": "can"}),
    ("stack_cube_curve", "curve", {"task": "can"}),
    ("stack_cube_ee_curve", "curve", {"task": "can"}),
    ("stack_cube_ee_128", "stack_cube_ee_100",
     {"backbone_kwargs": {"input_size": 168, "out_stride": 16}, "data": {"image_size": 84, "total_demos": 100}}),
])
def test_grid_differs_from_its_reference_only_in(grid, reference, moved):
    """Each run is a reference run with only ``moved`` changed (set back here to find it)."""
    ref = {run_id(r.config): r.config for r in load_grid(reference).runs}
    for r in load_grid(grid).runs:
        assert all(r.config[k] != v for k, v in moved.items())
        assert ref[run_id({**r.config, **moved})] == {**r.config, **moved}


def test_paper_grid_is_table_one():
    grid = load_grid("paper")
    rows = {}
    for r in grid.runs:
        c = r.config
        rows.setdefault(c["task"], set()).add((c["method"], c["backbone"]))
        assert c["weights"] == "pretrained" and c["adapter"]["num_keypoints"] == 16
        assert c["train"]["epochs"] == 1000 and c["train"]["batch_size"] == 512
        assert c["proxy"] == {"task": "lift", "num_demos": 100, "steps": 10000,
                              "terms": ["center", "spread", "div"], "batch_size": 64}
    common = {("e2e", "resnet50"), ("ss", "r3m"), ("ss", "dinov2"), ("ss", "vc1"), ("gap", "vc1")}
    assert rows["can"] == common | {("afa", "vc1")}
    for task in ("square", "tool_hang", "stack_cube"):
        assert rows[task] == common | {("afa", "r3m")}
    assert sorted({r.config["num_demos"] for r in grid.runs}) == [15, 20, 30, 50]
    assert sorted({r.config["seed"] for r in grid.runs}) == [0, 1, 2]
    terms = {tuple(sorted(r.config["proxy"]["terms"])) for r in load_grid("loss_ablation").runs}
    assert len(terms) == 7


def test_gpu_cell_is_a_table_one_cell_with_the_lite0_backbone():
    (cell,) = load_grid("gpu_cell").runs
    (paper,) = [r for r in load_grid("paper").runs if (r.config["task"], r.config["method"], r.config["num_demos"],
                                                       r.config["seed"]) == ("can", "gap", 15, 0)]
    changed = {k for k in paper.config.keys() | cell.config.keys() if paper.config.get(k) != cell.config.get(k)}
    assert changed == {"backbone", "backbone_kwargs", "data", "eval"}
    assert cell.config["backbone"] == "efficientnet_lite0" and cell.config["weights"] == "pretrained"
    assert cell.config["data"] == {**paper.config["data"], "total_demos": 15}  # only the demos the cell uses
    assert cell.config["eval"]["num_envs"] > 1


def test_paper_grid_validates_and_dry_runs_with_real_api(tmp_path):
    ok, why = real_api_available()
    if not ok:
        pytest.skip(f"real experiment API unavailable, cannot validate the paper grid: {why}")
    grid = load_grid("paper")
    plan = make_plan(grid, real_api())
    assert len(plan.runs) == 288 and plan.artifacts
    assert "288 run(s)" in format_plan(plan, tmp_path / "paper")


@pytest.mark.parametrize("name", sorted(set(SHIPPED) - {"paper"}))
def test_other_grids_validate_with_real_api(name):
    ok, why = real_api_available()
    if not ok:
        pytest.skip(f"real experiment API unavailable: {why}")
    make_plan(load_grid(name), real_api())


def test_plumbing_runs_each_table_one_cell_once_at_toy_sizes():
    paper = load_grid("paper")
    small = plumbing_grid(paper)
    assert small.name == "paper_plumbing"
    cells = {(r.config["task"], r.config["method"], r.config["backbone"]) for r in paper.runs}
    assert sorted((r.config["task"], r.config["method"], r.config["backbone"]) for r in small.runs) == sorted(cells)
    assert not {r.id for r in small.runs} & {r.id for r in paper.runs}  # never mixed with the grid's results
    for run in small.runs:
        c = run.config
        assert c["weights"] is None and (c["num_demos"], c["seed"]) == (2, 0)
        assert c["train"]["steps"] == 3 and c["train"]["epochs"] is None and c["proxy"]["steps"] == 3
        assert c["adapter"]["num_keypoints"] == 16 and c["proxy"]["terms"] == ["center", "spread", "div"]
        assert run.id == run_id(c)
    only_can = plumbing_grid(paper, filter_runs(paper.runs, parse_filters(["task=can"])))
    assert {r.config["task"] for r in only_can.runs} == {"can"} and len(only_can.runs) == 6


def test_plumbing_keeps_snapshots_and_batched_evaluation_at_their_smallest():
    for run in plumbing_grid(load_grid("curve")).runs:
        assert run.config["train"]["snapshot_at"] == [2] and run.config["train"]["steps"] == 3
    (cell,) = plumbing_grid(load_grid("gpu_cell")).runs
    assert cell.config["eval"]["num_envs"] == 2 and cell.config["eval"]["episodes"] == 2
    assert cell.config["eval"]["parallel_envs"] is True
    for run in plumbing_grid(load_grid("smoke")).runs:
        assert "num_envs" not in run.config["eval"] and run.config["eval"]["episodes"] == 1


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_every_shipped_grid_at_plumbing_sizes_validates_with_real_api(name):
    ok, why = real_api_available()
    if not ok:
        pytest.skip(f"real experiment API unavailable: {why}")
    make_plan(plumbing_grid(load_grid(name)), real_api())


def test_plumbing_flag_runs_the_shrunk_grid_into_its_own_folder(tmp_path):
    grid_file = write_grid(tmp_path, smoke_like())
    out = cli("--grid", str(grid_file), "--api", "test_grid:FAKE_API", "--results-root", str(tmp_path / "r"),
              "--plumbing", "--only", "method=ss", "--no-report")
    assert out.returncode == 0, out.stderr
    assert "grid fake_smoke_plumbing: 1 run(s) finished" in out.stdout  # 2 demo counts x 2 seeds -> one run
    (result,) = (tmp_path / "r" / "fake_smoke_plumbing").glob("*/result.json")
    cfg = json.loads(result.read_text())["config"]
    assert cfg["method"] == "ss" and cfg["train"]["steps"] == 3 and cfg["eval"]["episodes"] == 1
    assert not (tmp_path / "r" / "fake_smoke").exists()


def test_dry_run_without_api_lists_runs(tmp_path):
    ok, _ = real_api_available()
    if ok:
        pytest.skip("real experiment API importable; the runs-only fallback is not used")
    out = cli("--grid", "paper", "--dry-run", "--results-root", str(tmp_path))
    assert out.returncode == 0 and "288 run(s)" in out.stdout and "without validation" in out.stderr


def test_square_scenes_is_square_5seeds_with_gap_anchored_on_square_reset_scenes():
    reference = {r.id: r.config for r in load_grid("square_5seeds").runs}
    grid = load_grid("square_scenes")
    assert grid.name == "square_curve"  # one results folder: square_5seeds' runs are reused
    assert {r.id: r.config for r in grid.runs if r.id in reference} == reference  # all of them: one report
    new = [r.config for r in grid.runs if r.id not in reference]
    assert [c["seed"] for c in new] == [4, 3, 0, 1, 2]  # the seeds whose SS demos this machine rebuilds first
    for cfg in new:
        lift = next(c for c in reference.values() if (c["method"], c["seed"]) == ("gap", cfg["seed"]))
        assert cfg["proxy"] == {**lift["proxy"], "task": "square", "entities": ["square_nut"],
                                "frames": "resets", "num_demos": 2000}
        assert {**cfg, "proxy": lift["proxy"]} == lift


def test_default_scenes_is_the_default_grid_with_gap_anchored_on_can_reset_scenes():
    reference = {r.id: r.config for r in load_grid("default_8seeds").runs if r.config["seed"] <= 4}
    grid = load_grid("default_scenes")
    assert grid.name == "default"  # one results folder: the default grids' runs are reused
    assert {r.id: r.config for r in grid.runs if r.id in reference} == reference
    new = [r.config for r in grid.runs if r.id not in reference]
    assert [c["seed"] for c in new] == [0, 1, 2, 3, 4]
    for cfg in new:
        lift = next(c for c in reference.values() if (c["method"], c["seed"]) == ("gap", cfg["seed"]))
        assert cfg["proxy"] == {**lift["proxy"], "task": "can", "entities": ["can"], "frames": "resets",
                                "num_demos": 2000}
        assert {**cfg, "proxy": lift["proxy"]} == lift


def test_square_scenes_cover_is_square_scenes_with_the_cover_term_added():
    reference = {r.id: r.config for r in load_grid("square_scenes").runs}
    grid = load_grid("square_scenes_cover")
    assert grid.name == "square_curve"  # one results folder, one four-arm report
    assert {r.id: r.config for r in grid.runs if r.id in reference} == reference
    new = [r.config for r in grid.runs if r.id not in reference]
    assert [c["seed"] for c in new] == [4, 3, 0, 1, 2]
    for cfg in new:
        scenes = next(c for c in reference.values()
                      if c["seed"] == cfg["seed"] and c.get("proxy", {}).get("frames") == "resets")
        assert cfg["proxy"] == {**scenes["proxy"], "terms": ["center", "spread", "div", "cover"]}
        assert {**cfg, "proxy": scenes["proxy"]} == scenes
