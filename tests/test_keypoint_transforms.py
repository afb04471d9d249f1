"""The keypoint path as TorchRL pieces: VFMEncoder -> KeypointEncoder -> CatKeypoints."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from gap_rl.models.adapters import AttentivePooler, GlobalAvgPool, KeypointAdapter
from gap_rl.transforms import CatKeypoints, KeypointEncoder

CAMS = ["agentview", "wrist"]


def _adapters(channels=8, ks=(4, 6)):
    torch.manual_seed(0)
    return {c: KeypointAdapter(channels, k, 8) for c, k in zip(CAMS, ks)}


def test_cat_keypoints_keeps_the_camera_order_and_updates_the_spec():
    adapters = _adapters()
    td = TensorDict({(c, "features"): torch.randn(3, 8, 5, 5) for c in CAMS}, batch_size=[3])
    for order in (CAMS, CAMS[::-1]):
        out = CatKeypoints(order)(KeypointEncoder(adapters)(td.clone()))
        expected = torch.cat([out.get((c, "keypoints")) for c in order], dim=-2)
        assert torch.equal(out["keypoints"], expected)
    assert torch.equal(out["keypoints"][:, :6], out["wrist", "keypoints"])  # wrist first in the last order
    spec = Composite({(c, "features"): Unbounded(shape=(8, 5, 5)) for c in CAMS})
    spec = CatKeypoints(CAMS).transform_observation_spec(KeypointEncoder(adapters).transform_observation_spec(spec))
    assert spec["agentview", "keypoints"].shape == (4, 2) and spec["keypoints"].shape == (10, 2)


def test_keypoint_encoder_is_frozen_and_matches_the_adapters():
    adapters = _adapters()
    enc = KeypointEncoder(adapters)
    enc.train()
    assert not enc.adapters.training
    td = TensorDict({(c, "features"): torch.randn(2, 8, 5, 5) for c in CAMS}, batch_size=[2])
    out = enc(td.clone())
    assert out["wrist", "keypoints"].grad_fn is None  # no graph: a rollout cannot train them
    assert all(p.requires_grad for p in adapters["wrist"].parameters())  # a policy sharing them still trains
    with torch.no_grad():
        assert torch.allclose(out["wrist", "keypoints"], adapters["wrist"](td["wrist", "features"]))
    with pytest.raises(KeyError, match="no entry \\('agentview', 'features'\\)"):
        enc(td.exclude(("agentview", "features")))


@pytest.mark.parametrize("kind", ["keypoints", "embedding"])
def test_policy_encoder_reads_what_the_env_pipeline_writes(kind):
    """One implementation, two uses: the env's KeypointEncoder + concatenation and the policy's
    own adapters give the policy the same conditioning."""
    from gap_rl.policy import ObservationEncoder
    from gap_rl.transforms import cat_cameras

    torch.manual_seed(0)
    make = (lambda: KeypointAdapter(8, 4, 8)) if kind == "keypoints" else (lambda: GlobalAvgPool(8, out_dim=6))
    poolers = {c: make() for c in CAMS}
    encoder = ObservationEncoder(poolers, history=2, proprio_dim=3)
    assert encoder.out_key == kind
    td = TensorDict({(c, "features"): torch.randn(5, 2, 8, 5, 5) for c in CAMS}, batch_size=[5])
    proprio = torch.randn(5, 2, 3)
    from_features = encoder(td, proprio)
    env_side = cat_cameras(CAMS, kind)(KeypointEncoder(poolers, out_key=kind)(td.clone()))
    from_env = encoder(env_side.select(kind), proprio)  # no features: the joined entry is all it has
    torch.testing.assert_close(from_env, from_features.detach())
    assert from_features.shape == (5, encoder.out_dim)
    with pytest.raises(KeyError, match="no entry \\('agentview', 'features'\\)"):
        encoder(td.exclude(("agentview", "features")), proprio)


@pytest.mark.parametrize("pooler,dim", [(lambda: AttentivePooler(8, num_heads=2, out_dim=12), 12),
                                        (lambda: GlobalAvgPool(8, out_dim=6), 6)])
def test_baseline_poolers_write_a_vector_entry(pooler, dim):
    enc = KeypointEncoder({c: pooler() for c in CAMS}, out_key="embedding")
    spec = enc.transform_observation_spec(Composite({(c, "features"): Unbounded(shape=(8, 5, 5)) for c in CAMS}))
    assert spec["wrist", "embedding"].shape == (dim,)
    out = enc(TensorDict({(c, "features"): torch.randn(4, 8, 5, 5) for c in CAMS}, batch_size=[4]))
    assert out["agentview", "embedding"].shape == (4, dim)


@pytest.mark.slow
def test_pipeline_on_a_real_task_passes_check_env_specs():
    from gap_rl.envs import make_env
    from gap_rl.models.backbones import build_backbone
    from gap_rl.transforms import VFMEncoder

    backbone = build_backbone("efficientnet_lite0", weights="pretrained", input_size=64)  # 112 x 4 x 4
    adapters = _adapters(channels=backbone.out_channels)
    env = TransformedEnv(make_env("lift", image_size=32), Compose(
        VFMEncoder(backbone, CAMS, keep_pixels=False), KeypointEncoder(adapters), CatKeypoints(CAMS)))
    try:
        check_env_specs(env)
        rollout = env.rollout(4)
    finally:
        env.close()
    assert rollout["next", "keypoints"].shape == (4, 10, 2)
    assert torch.equal(rollout["next", "keypoints"],
                       torch.cat([rollout["next", c, "keypoints"] for c in CAMS], dim=-2))
    assert rollout["next", "keypoints"].abs().max() <= 1  # spatial-softmax coordinates in [-1, 1]
    with torch.no_grad():  # the same keypoints the policy's adapters give on the same features
        again = adapters["wrist"](rollout["next", "wrist", "features"])
    # The rollout ran the adapter one frame at a time, this call runs all four at once: the
    # convolutions may then pick other kernels (CPU-dependent) and round differently, which
    # moved coordinates near 0 by more than allclose's default atol of 1e-8 on the CI machine.
    # A wrong camera's adapter or stale features move them by ~0.1.
    assert torch.allclose(again, rollout["next", "wrist", "keypoints"], atol=1e-5)


def test_policy_encoder_refuses_mixed_pooler_kinds():
    from gap_rl.policy import ObservationEncoder

    with pytest.raises(ValueError, match="all give keypoints or all vectors"):
        ObservationEncoder({"agentview": KeypointAdapter(8, 4, 8), "wrist": GlobalAvgPool(8, out_dim=6)},
                           history=2, proprio_dim=3)
