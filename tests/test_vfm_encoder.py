import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from gap_rl.models.backbones import build_backbone
from gap_rl.transforms import VFMEncoder

from _dummy_env import TwoCameraEnv

pytestmark = pytest.mark.usefixtures("quiet_random_init")
CAMS = ("agentview", "wrist")


@pytest.fixture
def backbone():
    return build_backbone("resnet18", input_size=32, stages=3)


def test_encoder_in_transformed_env_passes_spec_check(backbone):
    base = TwoCameraEnv(size=32)
    base.set_seed(0)
    env = TransformedEnv(base, VFMEncoder(backbone, CAMS))
    check_env_specs(env)
    spec = env.observation_spec
    for cam in CAMS:
        assert spec[cam, "features"].shape == (256, 2, 2)
        assert (cam, "pixels") in spec.keys(True)
    rollout = env.rollout(3)
    assert rollout["next", "wrist", "features"].shape == (3, 256, 2, 2)


def test_dropping_pixels_updates_spec(backbone):
    base = TwoCameraEnv(size=32)
    base.set_seed(0)
    env = TransformedEnv(base, VFMEncoder(backbone, CAMS, keep_pixels=False))
    check_env_specs(env)
    assert ("agentview", "pixels") not in env.observation_spec.keys(True)
    assert "pixels" not in env.reset()["agentview"].keys()


def test_features_match_direct_backbone_call_on_buffer_batch(backbone):
    """On replay-buffer samples [B, T, H, W, 3] the transform equals the backbone on floats."""
    enc = VFMEncoder(backbone, CAMS, chunk_size=3)
    pixels = torch.randint(0, 256, (4, 2, 32, 32, 3), dtype=torch.uint8)
    batch = TensorDict({cam: {"pixels": pixels} for cam in CAMS}, batch_size=[4, 2])
    out = enc(batch)
    expected = backbone(pixels.permute(0, 1, 4, 2, 3).float() / 255)
    assert out["wrist", "features"].shape == (4, 2, 256, 2, 2)
    assert torch.allclose(out["agentview", "features"], expected, atol=1e-5)
    floats = TensorDict({cam: {"pixels": pixels.permute(0, 1, 4, 2, 3).float() / 255} for cam in CAMS}, batch_size=[4, 2])
    assert torch.allclose(enc(floats)["agentview", "features"], expected, atol=1e-5)


def test_one_backbone_per_camera_and_frozen(backbone):
    other = build_backbone("resnet18", input_size=32, stages=2)
    enc = VFMEncoder({"agentview": backbone, "wrist": other}, CAMS)
    pixels = torch.randint(0, 256, (1, 32, 32, 3), dtype=torch.uint8)
    out = enc(TensorDict({cam: {"pixels": pixels} for cam in CAMS}, batch_size=[1]))
    assert out["agentview", "features"].shape[1] == 256 and out["wrist", "features"].shape[1] == 128
    assert not any(p.requires_grad for p in enc.parameters())
    enc.train()
    assert not backbone.training


def test_bad_images_and_missing_cameras(backbone):
    enc = VFMEncoder(backbone, CAMS)
    with pytest.raises(ValueError, match=r"\('agentview', 'pixels'\).*\[\.\.\., H, W, 3\]"):
        enc(TensorDict({cam: {"pixels": torch.zeros(1, 3, 32, 32, dtype=torch.uint8)} for cam in CAMS}, batch_size=[1]))
    with pytest.raises(KeyError, match="wrist"):
        enc(TensorDict({"agentview": {"pixels": torch.zeros(1, 32, 32, 3, dtype=torch.uint8)}}, batch_size=[1]))
    with pytest.raises(KeyError, match="no backbone given for cameras \\['wrist'\\]"):
        VFMEncoder({"agentview": backbone}, CAMS)
