"""Device plumbing: names, run-config entries, and every stage computing where it is told.

The stage tests run under ``torch.set_default_device("meta")`` with an explicit device
(the CPU here, and CUDA too where there is one): a tensor a stage creates without
naming its device lands on ``meta``, and the first operation mixing it with the
stage's real tensors raises, so a forgotten ``device=`` fails the test even on a
machine without a GPU. What this cannot see on a CPU-only machine is a module or batch
left on the host (the host *is* the device then); run with CUDA present
(``bench/gpu_check.sh`` runs this file) the same tests catch that as well.
"""

from contextlib import contextmanager

import pytest
import torch
from tensordict import TensorDict

from gap_rl.config import ConfigError, RunConfig
from gap_rl.data.feature_cache import cached_features
from gap_rl.data.synthetic import ENTITIES, synthetic_episodes
from gap_rl.devices import DeviceError, check_device_name, module_device, resolve_device
from gap_rl.config import AdapterConfig, ProxyConfig, TrainConfig
from gap_rl.loops.pretrain import pretrain_gap
from gap_rl.loops.train_policy import train_policy
from gap_rl.methods import build_policy
from gap_rl.models.backbones.factory import backbone_from_config
from gap_rl.policy.actor import DiffusionChunkActor

pytestmark = pytest.mark.usefixtures("quiet_random_init")
CAMS = ("agentview", "wrist")
TINY = {"name": "resnet18", "input_size": 32, "stages": 1, "init_seed": 0}  # 64 x 8 x 8 at 32 px
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@contextmanager
def default_device_meta():
    """Tensors created without a device land on meta inside; the previous default is restored."""
    previous = torch.get_default_device()
    torch.set_default_device("meta")
    try:
        yield
    finally:
        torch.set_default_device(previous)


def _tiny_policy():
    torch.manual_seed(0)
    return build_policy("ss", cameras=CAMS, channels=64, proprio_dim=9, action_dim=7,
                        adapter_cfg={"num_keypoints": 4, "hidden_channels": 8},
                        policy_cfg={"down_dims": (16, 32), "step_embed_dim": 16})


def _assert_on(td, device: torch.device):
    for key, value in td.items(include_nested=True, leaves_only=True):
        assert value.device.type == device.type, (key, value.device)


# ------------------------------------------------------------------ names


def test_device_names_resolve_or_are_refused_naming_the_value_and_the_forms():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device(None) == resolve_device("auto")
    assert check_device_name(" CUDA:1 ") == "cuda:1"  # the form is checked, not the machine
    for bad in ("gpu", "cuda:x", "cuda1", "", 3, "meta"):
        with pytest.raises(DeviceError, match=r"device .*expected 'auto', 'cpu', 'cuda' or 'cuda:N'"):
            resolve_device(bad)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_asking_for_cuda_without_cuda_is_a_clear_error():
    with pytest.raises(DeviceError, match="'cuda:0': CUDA is not available on this machine"):
        resolve_device("cuda:0")


def test_run_config_device_and_autocast_are_checked():
    cfg = RunConfig.from_dict({})
    assert cfg.device == "auto" and cfg.backbone_autocast is None and cfg.eval.num_envs == 1
    assert RunConfig.from_dict({"device": "cuda:3", "backbone_autocast": "bf16"}).device == "cuda:3"
    with pytest.raises(ConfigError, match=r"run config 'device': device 'gpu': expected 'auto'"):
        RunConfig.from_dict({"device": "gpu"})
    with pytest.raises(ConfigError, match=r"run config 'backbone_autocast': expected null or 'bf16', got 'fp16'"):
        RunConfig.from_dict({"backbone_autocast": "fp16"})
    with pytest.raises(ConfigError, match=r"'eval.num_envs': must be > 0"):
        RunConfig.from_dict({"eval": {"num_envs": 0}})


def test_the_device_is_not_part_of_a_run_id_or_an_artefact_key_but_autocast_is():
    from gap_rl import experiment
    from gap_rl.grid.spec import GridError, Run, config_hash, run_id, with_where

    cfg = {"task": "can", "method": "gap", "backbone": "resnet18", "num_demos": 2, "seed": 0,
           "data": {"total_demos": 2}}
    assert run_id({**cfg, "device": "cuda"}) == run_id(cfg) and config_hash({**cfg, "device": "cpu"}) == config_hash(cfg)
    moved = with_where([Run(cfg, run_id(cfg), config_hash(cfg))], device="cuda:1")[0]
    assert moved.config["device"] == "cuda:1" and moved.id == run_id(cfg)
    with pytest.raises(GridError, match="'seed' is part of what a run computes"):
        with_where([moved], seed=1)
    keys = lambda c: [a.key for a in experiment.shared_artifacts(c)]  # noqa: E731
    assert keys({**cfg, "device": "cuda"}) == keys(cfg)
    assert keys({**cfg, "backbone_autocast": "bf16"})[-1] != keys(cfg)[-1]  # bf16 features: another adapter
    assert experiment.shared_artifacts({**cfg, "device": "cuda"})[-1].device == "cuda"


# ------------------------------------------------------------------ stages


@pytest.mark.parametrize("device", DEVICES)
def test_feature_cache_encodes_on_the_backbones_device_and_stores_fp16_on_the_host(tmp_path, device):
    episodes = synthetic_episodes(2, 3, size=32)
    backbone = backbone_from_config(TINY, device=device)
    assert module_device(backbone).type == device
    with default_device_meta():
        out, _ = cached_features(episodes, backbone, CAMS, tmp_path, {"path": "synthetic"})
    feats = out[1]["wrist", "features"]
    assert feats.device.type == "cpu" and feats.dtype == torch.float16 and feats.shape == (3, 64, 8, 8)
    expected = backbone(episodes[1]["wrist", "pixels"].to(device).permute(0, 3, 1, 2).float() / 255).cpu()
    torch.testing.assert_close(feats.float(), expected, atol=1e-2, rtol=1e-2)


def test_bf16_autocast_changes_the_features_and_their_cache_entry(tmp_path):
    episodes = synthetic_episodes(1, 3, size=32)
    full = backbone_from_config(TINY)
    half = backbone_from_config({**TINY, "autocast": "bf16"})
    assert half.provenance["kwargs"]["autocast"] == "bf16" and "autocast" not in full.provenance["kwargs"]
    images = episodes[0]["agentview", "pixels"].permute(0, 3, 1, 2).float() / 255
    a, b = full(images), half(images)
    assert b.dtype == torch.float32 and not torch.equal(a, b)
    torch.testing.assert_close(a, b, atol=0.1, rtol=0.1)  # the same features, at bf16 precision
    _, folder_full = cached_features(episodes, full, CAMS, tmp_path, {"path": "synthetic"})
    _, folder_half = cached_features(episodes, half, CAMS, tmp_path, {"path": "synthetic"})
    assert folder_full != folder_half


@pytest.mark.parametrize("device", DEVICES)
def test_gap_pretraining_runs_on_the_given_device(tmp_path, device):
    episodes, _ = cached_features(synthetic_episodes(3, 4, size=32), backbone_from_config(TINY), CAMS,
                                  tmp_path / "cache", {"path": "synthetic"})
    proxy, adapter = ProxyConfig(steps=2, batch_size=4), AdapterConfig(num_keypoints=4, hidden_channels=8)
    with default_device_meta():
        summary = pretrain_gap(episodes, ENTITIES, tmp_path / "gap", proxy, adapter, checkpoint_every=2,
                               backbone_meta={}, device=device)
    assert summary["fit"]["finished"] and summary["fit"]["steps"] == 2
    assert torch.isfinite(torch.tensor(summary["fit"]["last"]["loss"]))


@pytest.mark.parametrize("device", DEVICES)
def test_policy_training_runs_on_the_given_device(tmp_path, device):
    episodes, _ = cached_features(synthetic_episodes(2, 20, size=32), backbone_from_config(TINY), CAMS,
                                  tmp_path / "cache", {"path": "synthetic"})
    policy = _tiny_policy()
    cfg = TrainConfig(steps=2, batch_size=4, checkpoint_every=2, warmup_steps=0)
    with default_device_meta():
        summary = train_policy(episodes, policy, tmp_path / "train", cfg, device=device)
    assert module_device(policy).type == device and module_device(summary["ema_policy"]).type == device
    assert summary["fit"]["steps"] == 2


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("encode_in_actor", [False, True])
def test_actor_samples_a_chunk_on_the_policys_device_and_returns_it_on_the_envs(device, encode_in_actor):
    from gap_rl.transforms import VFMEncoder

    policy = _tiny_policy().to(device).eval()
    gen = torch.Generator().manual_seed(0)
    if encode_in_actor:
        encoder = VFMEncoder(backbone_from_config(TINY, device=device), CAMS, out_key="features")
        obs = {cam: {"pixels": torch.randint(0, 256, (3, 2, 32, 32, 3), dtype=torch.uint8, generator=gen)}
               for cam in CAMS}
    else:
        encoder = None
        obs = {cam: {"features": torch.randn(3, 2, 64, 8, 8, generator=gen)} for cam in CAMS}
    td = TensorDict({**obs, "observation": torch.randn(3, 2, 9, generator=gen)}, batch_size=[3])
    actor = DiffusionChunkActor(policy, num_inference_steps=2, seed=0, encoder=encoder)
    with default_device_meta():
        actor(td)
    chunk = td.get("action_chunk")
    assert chunk.device.type == "cpu" and chunk.shape == (3, 16, 7) and chunk.abs().max() <= 1
    assert ("agentview", "features") not in td.keys(True) or not encode_in_actor  # the caller's data is untouched
    _assert_on(td, torch.device("cpu"))


def test_each_envs_noise_depends_on_its_own_seed_only():
    policy = _tiny_policy().eval()
    gen = torch.Generator().manual_seed(0)
    obs = {cam: {"features": torch.randn(1, 2, 64, 8, 8, generator=gen).expand(3, -1, -1, -1, -1)} for cam in CAMS}
    td = TensorDict({**obs, "observation": torch.zeros(3, 2, 9)}, batch_size=[3])
    actor = DiffusionChunkActor(policy, num_inference_steps=2)
    actor.reset_noise([7, 8, 9])
    together = actor.sample(td)
    actor.reset_noise([8])
    alone = actor.sample(td[1:2])
    torch.testing.assert_close(alone[0], together[1])  # env 1's chunk does not depend on envs 0 and 2
    assert not torch.allclose(together[0], together[1])
