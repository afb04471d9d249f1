"""bench/placement_probe.py's probe on synthetic features whose answer is known."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

from gap_rl.models.adapters.io import build_adapter, save_adapters

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def probe():
    spec = importlib.util.spec_from_file_location("placement_probe", REPO / "bench" / "placement_probe.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def _blob_features(n, seed, channels=8, size=11):
    """One entity whose x/y (m) sets where a bright 1-cell blob sits in channel 0."""
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(n, 1, 2, generator=g) * 0.2 - 0.1
    feats = torch.randn(n, channels, size, size, generator=g) * 0.1
    cells = ((pos[:, 0] + 0.1) / 0.2 * (size - 1)).round().long()
    feats[torch.arange(n), 0, cells[:, 1], cells[:, 0]] += 5.0
    return feats, pos


def test_probe_reads_a_position_the_features_encode(probe):
    train_x, train_y = _blob_features(256, seed=0)
    test_x, test_y = _blob_features(64, seed=1)
    out = probe.fit_probe(train_x, train_y, test_x, test_y, steps=400, seed=0)
    error, guess = torch.tensor(out["test_cm"]).mean(), torch.tensor(out["mean_guess_cm"]).mean()
    assert guess > 4.0  # positions spread over 20 cm
    assert error < guess / 3, (error, guess)


def test_probe_of_unrelated_features_does_no_better_than_the_mean(probe):
    train_x, train_y = _blob_features(128, seed=0)
    test_x, test_y = _blob_features(64, seed=1)
    test_x = test_x[torch.randperm(64, generator=torch.Generator().manual_seed(2))]  # features of other scenes
    out = probe.fit_probe(train_x, train_y, test_x, test_y, steps=200, seed=0)
    assert torch.tensor(out["test_cm"]).mean() > 0.8 * torch.tensor(out["mean_guess_cm"]).mean()


def test_probe_starts_from_a_saved_adapter_without_changing_it(probe, tmp_path):
    adapter = build_adapter("keypoint", in_channels=8, num_keypoints=4, hidden_channels=16)
    save_adapters(tmp_path / "adapter", {"agentview": adapter},
                  {"kind": "keypoint", "kwargs": adapter.adapter_spec["kwargs"],
                   "backbone": {"name": "efficientnet_lite0", "kwargs": {"input_size": 168}}})
    init = probe.load_init(tmp_path / "adapter", "agentview", 168)
    before = {k: v.clone() for k, v in init.state_dict().items()}
    x, y = _blob_features(32, seed=0)
    probe.fit_probe(x, y, x, y, steps=5, seed=0, init=init)
    assert all(torch.equal(before[k], v) for k, v in init.state_dict().items())  # a copy was trained
    frozen = probe.fit_probe(x, y, x, y, steps=20, seed=0, init=init, freeze_init=True)
    moved = probe.fit_probe(x, y, x, y, steps=20, seed=0, init=init)
    assert frozen["train_cm"] != moved["train_cm"]  # fine-tuning the adapter changes the fit
    with pytest.raises(ValueError, match="freeze_init needs an init adapter"):
        probe.fit_probe(x, y, x, y, steps=1, seed=0, freeze_init=True)
    with pytest.raises(KeyError, match="no adapter for camera 'wrist'"):
        probe.load_init(tmp_path / "adapter", "wrist", 168)
    with pytest.raises(ValueError, match="168 px backbone input, the view uses 256"):
        probe.load_init(tmp_path / "adapter", "agentview", 256)


def test_probe_builds_the_fresh_pooler_it_is_asked_for(probe):
    x, y = _blob_features(64, seed=0)
    kp, afa32, afa = (probe.fresh_pooler(spec, 8, 16) for spec in ("ss", "afa:32", "afa"))
    assert (kp.flat_dim, afa32.flat_dim, afa.flat_dim) == (32, 32, 768)
    assert type(afa32).__name__ == "AttentivePooler" and type(kp).__name__ == "KeypointAdapter"
    a = probe.fit_probe(x, y, x, y, steps=30, seed=0, pooler="afa:32")
    assert a != probe.fit_probe(x, y, x, y, steps=30, seed=0)  # not the keypoint adapter's fit
    assert a == probe.fit_probe(x, y, x, y, steps=30, seed=0, pooler="afa:32")  # seeded
    for bad in ("afa:x", "ss:32", "mlp", "afa:0"):
        with pytest.raises(Exception, match="expected 'ss', 'afa' or 'afa:OUT_DIM'"):
            probe.pooler_arg(bad)
