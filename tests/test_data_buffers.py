"""Replay buffers over demos: Diffusion Policy windows and independent frames."""

import pytest
import torch
from tensordict import TensorDict

from gap_rl.data import EpisodeWindowSampler, make_frame_buffer, make_sequence_buffer

H = W = 8


def coded_episode(e: int, T: int, masks: bool = True) -> TensorDict:
    """Every entry encodes (episode, step) so windows can be checked exactly."""
    code = torch.arange(T, dtype=torch.float32) + 100 * e
    pix = (code % 256).to(torch.uint8)[:, None, None, None].expand(T, H, W, 3).clone()
    agent = {"pixels": pix}
    if masks:
        agent["masks"] = torch.zeros(T, 2, H, W, dtype=torch.bool)
        agent["masks"][:, 0] = True
    return TensorDict(
        {
            "agentview": agent,
            "wrist": {"pixels": pix.clone()},
            "observation": code[:, None].expand(T, 3).clone(),
            "action": code[:, None].expand(T, 2).clone() + 0.5,
            "state": code[:, None].double(),
            "reward": torch.zeros(T, 1),
            "done": torch.zeros(T, 1, dtype=torch.bool),
        },
        batch_size=[T],
    )


LENGTHS = [5, 20, 3]


@pytest.fixture
def episodes():
    return [coded_episode(e, T) for e, T in enumerate(LENGTHS)]


def test_sequence_windows_respect_episode_boundaries(episodes):
    history, horizon = 2, 16
    rb = make_sequence_buffer(episodes, history=history, horizon=horizon, batch_size=512, seed=0)
    s = rb.sample()
    assert s.batch_size == torch.Size([512])
    assert s["agentview", "pixels"].shape == (512, history, H, W, 3)
    assert s["observation"].shape == (512, history, 3)
    assert s["action"].shape == (512, horizon, 2)
    assert s["action_is_pad"].shape == (512, horizon) and s["action_is_pad"].dtype == torch.bool
    assert s["obs_is_pad"].shape == (512, history)
    assert "masks" not in s["agentview"].keys()  # not a default sequence key
    for b in range(512):
        e, t = int(s["episode"][b]), int(s["step"][b])
        T = LENGTHS[e]
        assert 0 <= t < T
        for j in range(history):
            src = t - (history - 1) + j
            assert s["observation"][b, j, 0].item() == 100 * e + max(src, 0)  # first frame repeated
            assert s["obs_is_pad"][b, j].item() == (src < 0)
            assert s["agentview", "pixels"][b, j, 0, 0, 0].item() == (100 * e + max(src, 0)) % 256
        for k in range(horizon):
            src = t + k
            assert s["action"][b, k, 0].item() == 100 * e + min(src, T - 1) + 0.5  # last action repeated
            assert s["action_is_pad"][b, k].item() == (src > T - 1)
    # every frame of every episode is a possible anchor, and all get drawn
    drawn = {(int(e), int(t)) for e, t in zip(s["episode"], s["step"])}
    assert drawn == {(e, t) for e, T in enumerate(LENGTHS) for t in range(T)}


def test_sequence_history_three_and_custom_keys(episodes):
    rb = make_sequence_buffer(
        episodes, history=3, horizon=4, batch_size=64, seed=1,
        keys=[("agentview", "pixels"), ("agentview", "masks"), "observation"],
    )
    s = rb.sample()
    assert s["agentview", "masks"].shape == (64, 3, 2, H, W)
    assert "wrist" not in s.keys()
    first = s["step"] == 0
    assert first.any()
    assert s["obs_is_pad"][first].tolist() == [[True, True, False]] * int(first.sum())
    assert s["index"].shape == (64, 3)


def test_sequence_max_action_pad_limits_anchors(episodes):
    rb = make_sequence_buffer(episodes, history=2, horizon=4, batch_size=256, seed=0, max_action_pad=1)
    s = rb.sample()
    assert s["action_is_pad"].sum(-1).max().item() <= 1
    # length 3, horizon 4, <= 1 padded step: only t = 0 qualifies
    assert set(s["step"][s["episode"] == 2].tolist()) == {0}
    assert set(s["step"][s["episode"] == 1].tolist()) == set(range(0, 18))  # 20 - 4 + 1
    with pytest.raises(ValueError, match="long enough"):
        make_sequence_buffer([coded_episode(0, 2)], horizon=8, max_action_pad=0)


def test_sequence_buffer_reproducible_with_seed(episodes, tmp_path):
    a = make_sequence_buffer(episodes, horizon=4, batch_size=8, seed=7, scratch_dir=tmp_path)
    b = make_sequence_buffer(episodes, horizon=4, batch_size=8, seed=7, scratch_dir=tmp_path)
    c = make_sequence_buffer(episodes, horizon=4, batch_size=8, seed=8)
    for _ in range(3):
        sa, sb, sc = a.sample(), b.sample(), c.sample()
        assert torch.equal(sa["index"], sb["index"])
        assert torch.equal(sa["action"], sb["action"])
    assert not torch.equal(a.sample()["index"], c.sample()["index"])
    # memmap files went to (fresh sub-folders of) the scratch dir
    assert len([p for p in tmp_path.iterdir() if p.name.startswith("gap_rl_rb_")]) == 2


def test_buffers_are_read_only(episodes):
    rb = make_sequence_buffer(episodes[:1], horizon=4, batch_size=4, seed=0)
    assert isinstance(rb.sampler, EpisodeWindowSampler) and rb.sampler.num_anchors == 5
    with pytest.raises(RuntimeError, match="allow writing"):
        rb.extend(rb.storage[0:2])
    fb = make_frame_buffer(episodes[:1], batch_size=4, seed=0)
    with pytest.raises(RuntimeError, match="allow writing"):
        fb.extend(fb.storage[0:2])


def test_short_episode_fully_padded():
    rb = make_sequence_buffer([coded_episode(0, 1)], horizon=5, batch_size=3, seed=0)
    s = rb.sample()
    assert s["action_is_pad"].tolist() == [[False, True, True, True, True]] * 3
    assert s["obs_is_pad"].tolist() == [[True, False]] * 3
    assert torch.all(s["action"] == 0.5)


def test_frame_buffer(episodes):
    rb = make_frame_buffer(episodes, batch_size=32, seed=0)
    s = rb.sample()
    assert s.batch_size == torch.Size([32])
    assert s["agentview", "pixels"].shape == (32, H, W, 3)
    assert s["agentview", "masks"].shape == (32, 2, H, W)
    assert s["wrist", "pixels"].shape == (32, H, W, 3)
    assert "observation" not in s.keys() and "action" not in s.keys()
    for b in range(32):
        e, t = int(s["episode"][b]), int(s["step"][b])
        assert s["agentview", "pixels"][b, 0, 0, 0].item() == (100 * e + t) % 256
    again = make_frame_buffer(episodes, batch_size=32, seed=0).sample()
    assert torch.equal(again["index"], s["index"])
    assert len(rb) == sum(LENGTHS)


def test_frame_buffer_keys_and_errors(episodes):
    rb = make_frame_buffer(episodes, keys=[("agentview", "pixels")], batch_size=4, seed=0)
    assert set(rb.sample().keys(True, True)) == {("agentview", "pixels"), "episode", "step", "index"}
    with pytest.raises(KeyError, match="episode 1"):
        make_frame_buffer([episodes[0], episodes[1].exclude("wrist")], keys=[("wrist", "pixels")])
    with pytest.raises(ValueError):
        make_frame_buffer([])
    with pytest.raises(ValueError):
        make_sequence_buffer([])
