"""pretrain -> train -> evaluate through their command lines, on a tiny synthetic proxy."""

import json

import pytest
import torch

from gap_rl import evaluate as evaluate_cli
from gap_rl import pretrain as pretrain_cli
from gap_rl import train as train_cli
from gap_rl.data import DemoWriter
from gap_rl.data.synthetic import ENTITIES, synthetic_episodes
from gap_rl.policy.io import load_policy

pytestmark = pytest.mark.usefixtures("quiet_random_init")
BACKBONE = ["--backbone", "resnet18", "--backbone-kwargs", '{"input_size": 32, "stages": 1}']


def write_demos(path, n=3, length=20):
    episodes = synthetic_episodes(n, length, size=32)
    for ep in episodes:
        ep.set("state", torch.zeros(length, 4, dtype=torch.float64))
        ep.set("reward", torch.zeros(length, 1))
        ep.set("done", torch.zeros(length, 1, dtype=torch.bool))
    with DemoWriter(path, {"env_name": "synthetic"}, entities=list(ENTITIES)) as writer:
        for ep in episodes:
            writer.append(ep)
    return path


@pytest.mark.slow
def test_pretrain_train_evaluate_commands(tmp_path):
    data = write_demos(tmp_path / "synthetic.hdf5")
    cache = ["--cache-dir", str(tmp_path / "cache")]
    assert pretrain_cli.main(["--data", str(data), "--out", str(tmp_path / "gap"), "--steps", "6", "--batch-size", "8",
                              "--num-keypoints", "4", "--hidden", "8", *BACKBONE, *cache]) == 0
    assert (tmp_path / "gap" / "adapter" / "adapter.json").is_file()

    assert train_cli.main(["--data", str(data), "--out", str(tmp_path / "pol"), "--num-demos", "2", "--method", "gap",
                           "--adapter", str(tmp_path / "gap" / "adapter"), "--steps", "4", "--batch-size", "4",
                           "--down-dims", "16", "32", *cache]) == 0
    policy, meta = load_policy(tmp_path / "pol" / "policy")
    assert meta["method"] == "gap" and meta["backbone"]["kwargs"] == {"input_size": 32, "stages": 1}
    assert policy.action_normalizer.fitted

    out = tmp_path / "eval.json"
    assert evaluate_cli.main(["--policy", str(tmp_path / "pol" / "policy"), "--task", "lift", "--episodes", "1",
                              "--max-episode-steps", "10", "--image-size", "32", "--inference-steps", "2",
                              "--out", str(out), "--videos", str(tmp_path / "videos"), "--num-videos", "1"]) == 0
    result = json.loads(out.read_text())
    assert result["episodes"] == 1 and result["episode_lengths"] == [10]
    assert result["backbone_provenance"]["pretrained"] is False
    assert len(list((tmp_path / "videos").glob("episode000_*.mp4"))) == 1


@pytest.mark.slow
def test_train_end_to_end_method_saves_a_loadable_policy(tmp_path):
    data = write_demos(tmp_path / "synthetic.hdf5", n=2)
    assert train_cli.main(["--data", str(data), "--out", str(tmp_path / "e2e"), "--num-demos", "2", "--method", "e2e",
                           "--steps", "2", "--batch-size", "4", "--num-keypoints", "4", "--hidden", "8",
                           "--down-dims", "16", "32", *BACKBONE]) == 0
    policy, meta = load_policy(tmp_path / "e2e" / "policy")
    assert meta["method"] == "e2e" and meta["backbone"]["kwargs"]["frozen"] is False
    trained_backbone = policy.encoder.poolers["wrist"].backbone
    assert trained_backbone.training is False and any(p.requires_grad for p in trained_backbone.parameters())
