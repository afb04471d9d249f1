"""bench/placement_probe.py's probe on synthetic features whose answer is known."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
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


def _quat_of_yaw(yaw):
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def test_targets_hold_yaw_up_to_the_objects_symmetry(probe):
    poses = {"nut": (np.array([0.1, -0.2, 0.8]), _quat_of_yaw(0.3)),
             "cube": (np.array([0.0, 0.05, 0.8]), _quat_of_yaw(0.3 + np.pi / 2))}
    plain = probe.placement_targets(poses)
    assert plain.shape == (2, 2) and np.allclose(plain, [[0.1, -0.2], [0.0, 0.05]])
    once = probe.placement_targets(poses, yaw_order=1)
    assert np.allclose(once[0, 2:], [np.cos(0.3), np.sin(0.3)], atol=1e-6)
    assert not np.allclose(once[0, 2:], once[1, 2:], atol=1e-3)  # a quarter turn apart
    quarter = probe.placement_targets(poses, yaw_order=4)
    assert np.allclose(quarter[0, 2:], quarter[1, 2:], atol=1e-5)  # the same to a cube
    assert probe.yaw_of(_quat_of_yaw(-2.5)) == pytest.approx(-2.5)


def test_yaw_errors_are_wrapped_angles_in_degrees_of_yaw(probe):
    def target(yaw, order):
        return torch.tensor([[[0.0, 0.0, np.cos(order * yaw), np.sin(order * yaw)]]], dtype=torch.float32)

    # 179 deg against -179 deg is 2 deg of yaw, not 358
    err = probe.placement_errors(target(np.deg2rad(179), 1), target(np.deg2rad(-179), 1), yaw_order=1)
    assert err["yaw_deg"][0] == pytest.approx(2.0, abs=1e-3) and err["cm"] == [[0.0, 0.0]]
    # to a cube 10 deg and 80 deg are 20 deg apart (80 is -10 after a quarter turn)
    err = probe.placement_errors(target(np.deg2rad(10), 4), target(np.deg2rad(80), 4), yaw_order=4)
    assert err["yaw_deg"][0] == pytest.approx(20.0, abs=1e-3)


def _handle_features(n, seed, channels=8, size=15):
    """One object at a random cell with a handle 4 cells away in the direction of its yaw:
    a body blob in channel 0 and a handle blob in channel 1."""
    g = torch.Generator().manual_seed(seed)
    centre = torch.randint(4, size - 4, (n, 2), generator=g)
    yaw = torch.rand(n, generator=g) * 2 * torch.pi - torch.pi
    handle = (centre + 4 * torch.stack([torch.cos(yaw), torch.sin(yaw)], 1)).round().long()
    feats = torch.randn(n, channels, size, size, generator=g) * 0.1
    rows = torch.arange(n)
    feats[rows, 0, centre[:, 1], centre[:, 0]] += 5.0
    feats[rows, 1, handle[:, 1], handle[:, 0]] += 5.0
    targets = torch.stack([centre[:, 0] * 0.01, centre[:, 1] * 0.01, torch.cos(yaw), torch.sin(yaw)], 1)
    return feats, targets[:, None].float()


def test_probe_reads_a_yaw_the_features_encode_and_not_one_they_do_not(probe):
    train_x, train_y = _handle_features(256, seed=0)
    test_x, test_y = _handle_features(128, seed=1)
    out = probe.fit_probe(train_x, train_y, test_x, test_y, steps=400, seed=0, yaw_order=1, hidden=32)
    guess = out["mean_guess_yaw_deg"][0]
    assert guess > 60.0  # yaw uniform over the full turn: about 90 deg from any one guess
    assert out["test_yaw_deg"][0] < guess / 2, out
    shuffled = test_x[torch.randperm(128, generator=torch.Generator().manual_seed(2))]
    blind = probe.fit_probe(train_x, train_y, shuffled, test_y, steps=100, seed=0, yaw_order=1, hidden=32)
    assert blind["test_yaw_deg"][0] > 0.7 * guess


def test_probe_refuses_targets_that_do_not_match_the_yaw_order(probe):
    x, y = _blob_features(8, seed=0)
    with pytest.raises(ValueError, match="yaw_order 1"):
        probe.fit_probe(x, y, x, y, steps=1, seed=0, yaw_order=1)
