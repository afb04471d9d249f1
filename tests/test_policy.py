import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import CatFrames, Compose, InitTracker, TransformedEnv, UnsqueezeTransform

from gap_rl.models.adapters import KeypointAdapter
from gap_rl.models.backbones import build_backbone
from gap_rl.models.unet1d import ConditionalUnet1D, TemporalConv1d
from gap_rl.objectives.diffusion import DiffusionPolicyLoss
from gap_rl.policy import DiffusionPolicy, MinMaxNormalizer, ObservationEncoder
from gap_rl.policy.actor import DiffusionChunkActor, receding_horizon_actor
from gap_rl.transforms import VFMEncoder

from _dummy_env import TwoCameraEnv

CAMS = ("agentview", "wrist")


def small_policy(channels=8, proprio=9, action=7, history=2):
    encoder = ObservationEncoder(
        {cam: KeypointAdapter(channels, num_keypoints=4, hidden_channels=8) for cam in CAMS},
        history=history, proprio_dim=proprio,
    )
    return DiffusionPolicy(encoder, action_dim=action, proprio_dim=proprio, down_dims=(16, 32), step_embed_dim=16)


def test_unet_shapes_and_bad_horizon():
    unet = ConditionalUnet1D(7, 20, down_dims=(16, 32, 64), step_embed_dim=16)
    out = unet(torch.randn(3, 16, 7), torch.tensor([0, 5, 99]), torch.randn(3, 20))
    assert out.shape == (3, 16, 7)
    with pytest.raises(ValueError, match="divisible by 4"):
        unet(torch.randn(3, 10, 7), torch.zeros(3), torch.randn(3, 20))


@pytest.mark.parametrize("cin,cout,kernel,stride,padding", [(7, 16, 5, 1, 2), (16, 16, 3, 2, 1), (32, 7, 1, 1, 0)])
def test_temporal_conv_matches_the_library_convolution_in_value_and_gradient(cin, cout, kernel, stride, padding):
    torch.manual_seed(0)
    ours = TemporalConv1d(cin, cout, kernel, stride=stride, padding=padding)
    ref = torch.nn.Conv1d(cin, cout, kernel, stride=stride, padding=padding)
    ref.load_state_dict(ours.state_dict())  # same parameters, same keys
    x = torch.randn(5, cin, 16, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_(True)
    out, out_ref = ours(x), ref(x_ref)
    assert out.shape == out_ref.shape
    torch.testing.assert_close(out, out_ref, rtol=1e-5, atol=1e-5)
    weights = torch.randn_like(out)
    (out * weights).sum().backward()
    (out_ref * weights).sum().backward()
    torch.testing.assert_close(x.grad, x_ref.grad, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ours.weight.grad, ref.weight.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(ours.bias.grad, ref.bias.grad, rtol=1e-4, atol=1e-4)


def test_unet_with_modulations_of_several_steps_matches_per_step_calls():
    from gap_rl.models.unet1d import select_modulations

    unet = ConditionalUnet1D(7, 20, down_dims=(16, 32, 64), step_embed_dim=16).eval()
    x, cond, steps = torch.randn(3, 16, 7), torch.randn(3, 20), torch.tensor([90, 50, 10])
    with torch.no_grad():
        mods = unet.modulations(steps.repeat_interleave(3), cond.repeat(3, 1))
        for i, t in enumerate(steps):
            expected = unet(x, t, cond)
            torch.testing.assert_close(unet(x, t, cond, modulations=select_modulations(mods, i, 3)), expected)
        assert not torch.allclose(unet(x, steps[0], cond), unet(x, steps[1], cond))


def test_normalizer_round_trip_and_constant_dims():
    data = torch.stack([torch.linspace(-3, 5, 50), torch.full((50,), 2.0)], dim=1)
    norm = MinMaxNormalizer(2).fit(data)
    z = norm.normalize(data)
    assert z[:, 0].min() == pytest.approx(-1) and z[:, 0].max() == pytest.approx(1)
    assert torch.all(z[:, 1] == 0)
    assert torch.allclose(norm.denormalize(z), data, atol=1e-5)
    with pytest.raises(ValueError, match="NaN"):
        norm.fit(torch.tensor([[float("nan"), 0.0]]))


def _one_demo_batch(policy, n=32):
    gen = torch.Generator().manual_seed(1)
    feats = {cam: {"features": torch.randn(1, 2, 8, 5, 5, generator=gen).expand(n, -1, -1, -1, -1)} for cam in CAMS}
    chunk = torch.linspace(-1, 1, 16)[:, None].expand(16, 7)
    return TensorDict(
        {**feats, "observation": torch.randn(1, 2, 9, generator=gen).expand(n, -1, -1),
         "action": chunk.expand(n, 16, 7).clone(), "action_is_pad": torch.zeros(n, 16, dtype=torch.bool)},
        batch_size=[n],
    )


def test_loss_decreases_when_overfitting_one_demo():
    policy = small_policy()
    batch = _one_demo_batch(policy)
    policy.action_normalizer.fit(batch["action"])
    policy.proprio_normalizer.fit(batch["observation"])
    loss_fn = DiffusionPolicyLoss(policy)
    optim = torch.optim.AdamW(loss_fn.parameters(), lr=3e-3)
    history = []
    for _ in range(150):
        loss = loss_fn(batch)["loss_diffusion"]
        optim.zero_grad()
        loss.backward()
        optim.step()
        history.append(loss.item())
    first, last = sum(history[:10]) / 10, sum(history[-10:]) / 10
    assert last < 0.5 * first, (first, last)


def test_pad_mask_restricts_the_mean_and_all_padded_is_zero():
    policy = small_policy()
    batch = _one_demo_batch(policy, n=4)
    loss_fn = DiffusionPolicyLoss(policy)
    torch.manual_seed(0)
    full = loss_fn(batch)["loss_diffusion"]
    batch["action_is_pad"][:, 8:] = True
    torch.manual_seed(0)
    half = loss_fn(batch)["loss_diffusion"]
    assert torch.isfinite(half) and half.item() != pytest.approx(full.item())
    batch["action_is_pad"][:] = True
    assert loss_fn(batch)["loss_diffusion"].item() == 0.0
    with pytest.raises(ValueError, match=r"\[B, 16, 7\]"):
        loss_fn(TensorDict(action=torch.zeros(4, 8, 7), batch_size=[4]))


@pytest.mark.usefixtures("quiet_random_init")
def test_chunked_actor_in_env_replans_every_8_steps():
    backbone = build_backbone("resnet18", input_size=32, stages=1)  # 64 channels, 8x8
    encoder = ObservationEncoder(
        {cam: KeypointAdapter(64, num_keypoints=4, hidden_channels=8) for cam in CAMS}, history=2, proprio_dim=9
    )
    policy = DiffusionPolicy(encoder, action_dim=7, proprio_dim=9, down_dims=(16, 32), step_embed_dim=16)
    base = TwoCameraEnv(size=32)
    base.set_seed(0)
    env = TransformedEnv(base, Compose(
        InitTracker(),
        VFMEncoder(backbone, CAMS, keep_pixels=False),
        UnsqueezeTransform(-4, in_keys=[(cam, "features") for cam in CAMS]),
        CatFrames(N=2, dim=-4, in_keys=[(cam, "features") for cam in CAMS]),
        UnsqueezeTransform(-2, in_keys=["observation"]),
        CatFrames(N=2, dim=-2, in_keys=["observation"]),
    ))
    actor = DiffusionChunkActor(policy, num_inference_steps=3, seed=0)
    calls = []
    actor.register_forward_hook(lambda *args: calls.append(1))
    rollout = env.rollout(20, receding_horizon_actor(actor, execute=8), break_when_any_done=False)
    assert rollout["action"].shape == (20, 7)
    assert rollout["action"].abs().max() <= 1.0
    assert len(calls) == 3  # steps 0, 8, 16
    assert rollout["agentview", "features"].shape == (20, 2, 64, 8, 8)


@pytest.mark.usefixtures("quiet_random_init")
def test_encoding_at_replan_time_gives_the_same_actions_with_fewer_backbone_calls():
    from gap_rl.loops.evaluate import policy_actor, policy_env

    backbone = build_backbone("resnet18", input_size=32, stages=1)
    encoder = ObservationEncoder(
        {cam: KeypointAdapter(64, num_keypoints=4, hidden_channels=8) for cam in CAMS}, history=2, proprio_dim=9
    )
    policy = DiffusionPolicy(encoder, action_dim=7, proprio_dim=9, down_dims=(16, 32), step_embed_dim=16).eval()
    frames_encoded = []
    backbone.register_forward_hook(lambda mod, args, out: frames_encoded.append(args[0].shape[0]))
    actions = {}
    for every_step in (True, False):
        env = policy_env(TwoCameraEnv(size=32), policy, backbone, encode_every_step=every_step)
        env.set_seed(0)
        env.observation_spec  # noqa: B018 (the spec's shape probe is not an encoded frame)
        frames_encoded.clear()
        actor = policy_actor(policy, backbone, num_inference_steps=3, seed=0, encode_every_step=every_step)
        with torch.no_grad():
            rollout = env.rollout(20, actor, break_when_any_done=False)
        actions[every_step] = rollout["action"]
        encoded = sum(frames_encoded)
        if every_step:
            assert encoded == 2 * 21  # both cameras, reset + 20 steps
            # the env ran the policy's adapters and joined the cameras: the policy read that entry
            assert rollout["keypoints"].shape == (20, 2, 8, 2)  # [T, history, 4 + 4 keypoints, xy]
            torch.testing.assert_close(rollout["keypoints"][:, -1, 4:], rollout["wrist", "keypoints"])  # latest frame
        else:
            assert encoded == 2 * 2 * 3  # both cameras x history 2, at steps 0, 8, 16
            assert ("agentview", "features") not in rollout.keys(True)
    torch.testing.assert_close(actions[True], actions[False], atol=1e-5, rtol=0)
    assert actions[True].std() > 0


def test_parameter_counts_come_from_the_trained_policy():
    from gap_rl.loops.ema import EMA
    from gap_rl.methods import trainable_parameters

    policy = small_policy()
    counts = trainable_parameters(policy)
    adapters = sum(p.numel() for p in policy.encoder.parameters())
    assert counts["trainable"] == counts["total"] > adapters == counts["encoder_trainable"] > 0
    assert trainable_parameters(EMA(policy).averaged)["trainable"] == 0  # why the EMA copy must not be counted
