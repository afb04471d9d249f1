"""One grid run through ``run_experiment`` on the CPU: a synthetic Lift demo file in the shared
folder, a few training steps, one short evaluation in the real simulator."""

import json

import pytest

from gap_rl import experiment
from gap_rl.loops.datasets import training_demos_record
from test_cli import write_demos

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("quiet_random_init")]

CONFIG = {
    "task": "lift", "method": "ss", "backbone": "resnet18", "weights": None, "num_demos": 2, "seed": 0,
    "backbone_kwargs": {"input_size": 32, "stages": 1},
    "data": {"image_size": 32, "total_demos": 3},
    "adapter": {"num_keypoints": 4, "hidden_channels": 8},
    "policy": {"down_dims": [16, 32]},
    "train": {"steps": 4, "batch_size": 4, "checkpoint_every": 2, "snapshot_at": [2]},
    "eval": {"episodes": 1, "max_episode_steps": 10, "num_inference_steps": 2},
}


def test_a_run_trains_on_the_first_demos_of_the_shared_file_and_records_them(tmp_path):
    shared = tmp_path / "shared"
    target = experiment.shared_artifacts(experiment.with_defaults(CONFIG))[0]
    demo_file = experiment.artifact_path(target, shared)
    demo_file.parent.mkdir(parents=True)
    write_demos(demo_file, n=3)  # complete: the run reads it and collects nothing

    metrics = experiment.run_experiment(CONFIG, tmp_path / "run", shared)

    assert metrics["demos"] == training_demos_record(demo_file, 2)
    assert metrics["demos"]["num_demos"] == 2 and metrics["demos"]["last"] == "demo_1"
    assert metrics["demos"]["content_sha256"] != training_demos_record(demo_file, 3)["content_sha256"]
    assert metrics["episodes"] == 1 and 0 <= metrics["successes"] <= 1
    assert [point["step"] for point in metrics["curve"]] == [2, 4]
    assert metrics["provenance"]["pretrained"] is False
    saved = json.loads((tmp_path / "run" / "policy" / "policy.json").read_text())
    assert saved["num_demos"] == 2 and saved["method"] == "ss"


def test_a_gap_adapter_records_the_scene_file_it_was_pre_trained_on(tmp_path):
    """The adapter artefact's key leaves out the proxy task and frames (its demo file's key
    holds them), so its record must take them from the file, not from ProxyConfig's defaults."""
    cfg = experiment.with_defaults({**CONFIG, "method": "gap", "proxy": {
        "task": "stack_cube_ee", "frames": "resets", "num_demos": 3, "steps": 2, "batch_size": 4}})
    _, scenes, adapter = experiment.shared_artifacts(cfg)
    scene_file = experiment.artifact_path(scenes, tmp_path)
    scene_file.parent.mkdir(parents=True)
    write_demos(scene_file, n=3, length=1, env_args={
        "env_name": "StackCube-v1", "gap_rl": {"task": "stack_cube_ee", "frames": "resets"}})

    path = experiment.build_artifact(adapter, tmp_path)

    record = json.loads((path / "adapter" / "adapter.json").read_text())["pretraining"]
    assert record["data"] == training_demos_record(scene_file, 3)
    assert record["data"]["task"] == "stack_cube_ee" and record["data"]["episodes"] == "resets"
    assert not {"task", "frames", "num_demos"} & set(record["config"]["proxy"])
    assert record["config"]["proxy"]["steps"] == 2


def test_a_gap_run_records_the_adapter_it_started_from(tmp_path):
    """A GAP run's result names the adapter it started from: its artefact, the digest of its
    weights file (comparable across hosts that pre-trained it again) and its pre-training demos."""
    from gap_rl.models.adapters.io import WEIGHTS_FILE
    from gap_rl.models.backbones.weights import sha256

    cfg = {**CONFIG, "method": "gap", "proxy": {"task": "lift", "num_demos": 3, "steps": 2, "batch_size": 4}}
    target, proxy_demos, adapter = experiment.shared_artifacts(experiment.with_defaults(cfg))
    for path in {experiment.artifact_path(a, tmp_path / "shared") for a in (target, proxy_demos)}:
        path.parent.mkdir(parents=True, exist_ok=True)  # Lift is target and proxy here: maybe one file
        write_demos(path, n=3)

    metrics = experiment.run_experiment(cfg, tmp_path / "run", tmp_path / "shared")

    adapter_dir = experiment.artifact_path(adapter, tmp_path / "shared") / "adapter"
    assert metrics["init"] == {
        "kind": "gap_adapter", "key": adapter.key, "weights_sha256": sha256(adapter_dir / WEIGHTS_FILE),
        "pretraining_data": training_demos_record(experiment.artifact_path(proxy_demos, tmp_path / "shared"), 3)}
