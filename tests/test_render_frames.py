"""Rendering only the frames the actor replans from gives the episodes of rendering all."""

import dataclasses

import numpy as np
import pytest
import torch

from gap_rl.config import EvalConfig
from gap_rl.envs import TASKS, make_env
from gap_rl.envs.base import Backend, Frame, SimTaskEnv
from gap_rl.loops.evaluate import evaluate_policy, policy_actor, policy_env
from gap_rl.methods import build_policy
from gap_rl.models.backbones.factory import backbone_from_config
from gap_rl.policy.actor import DiffusionChunkActor, ReplanFrames

pytestmark = pytest.mark.usefixtures("quiet_random_init")
CAMS = ("agentview", "wrist")
TINY = {"name": "resnet18", "input_size": 32, "stages": 1, "init_seed": 0}


class CountingBackend(Backend):
    """Step ``t``'s images are a seeded random pattern of that step (all zeros when not
    rendered, as a real backend gives); records each step's render flag."""

    def __init__(self, size=32):
        self.spec = dataclasses.replace(TASKS["lift"], sim_id="CountingScene")  # a scene without stages
        self.camera_names = CAMS
        self.size = size
        self.t, self.renders = 0, []

    def _frame(self, rendered: bool) -> Frame:
        pattern = np.random.default_rng(self.t).integers(1, 256, (2, self.size, self.size, 3), dtype=np.uint8)
        images = {cam: pattern[i] * rendered for i, cam in enumerate(CAMS)}
        return Frame(images=images, segmentation=None, proprio=np.full(9, self.t, np.float32),
                     state=np.zeros(3), success=False)

    def seed(self, seed):
        pass

    def reset(self):
        self.t, self.renders = 0, []
        return self._frame(True)

    def step(self, action, render=True):
        self.t += 1
        self.renders.append(render)
        return self._frame(render), 0.0

    def state_dim(self):
        return 3


def _tiny_policy(history=2, action_dim=7):
    torch.manual_seed(0)
    return build_policy("ss", cameras=CAMS, channels=64, proprio_dim=9, action_dim=action_dim,
                        adapter_cfg={"num_keypoints": 4, "hidden_channels": 8},
                        policy_cfg={"down_dims": (16, 32), "step_embed_dim": 16, "history": history}).eval()


def _rollout(base_env, policy, backbone, steps, execute, frames, windows=None):
    base_env.render_frames = frames
    env = policy_env(base_env, policy, backbone, encode_every_step=False)
    env.set_seed(0)
    actor = policy_actor(policy, backbone, num_inference_steps=2, execute=execute, seed=0, encode_every_step=False)
    if windows is not None:
        chunk_actor = actor.actor
        assert isinstance(chunk_actor, DiffusionChunkActor)
        chunk_actor.register_forward_pre_hook(  # each frame of the window, both cameras: [N, H * W * 3]
            lambda mod, args: windows.append(torch.stack([args[0][cam, "pixels"] for cam in CAMS]).flatten(-3)
                                             .flatten(0, -2)))
    with torch.no_grad():
        return env.rollout(steps, actor, break_when_any_done=False)


@pytest.mark.parametrize("execute, history", [(8, 2), (3, 1), (2, 3), (5, 2)])
def test_the_actor_only_reads_rendered_frames_and_acts_as_with_every_frame(execute, history):
    backbone, policy = backbone_from_config(TINY), _tiny_policy(history)
    steps = 3 * execute + 2
    windows, backend = [], CountingBackend()
    env = SimTaskEnv(backend, image_size=32, masks=False, max_episode_steps=100, check_frames=False)
    frames = policy_actor(policy, backbone, execute=execute).frames_read
    assert frames == ReplanFrames(every=execute, history=history)
    every = _rollout(env, policy, backbone, steps, execute, None)
    assert backend.renders == [True] * steps
    lazy = _rollout(env, policy, backbone, steps, execute, frames, windows)
    assert backend.renders == [frames(t) for t in range(1, steps + 1)]
    assert sum(backend.renders) < steps or history >= execute
    assert len(windows) == -(-steps // execute)  # one window per replan
    for window in windows:  # no frame in a replan's window is blank
        assert window.shape[0] == 2 * history and window.amax(-1).min() > 0
    assert torch.equal(lazy["action"], every["action"])
    skipped = ~torch.tensor(backend.renders)
    latest = lazy["next", "agentview", "pixels"][:, -1]  # (the env keeps a history of frames)
    assert not latest[skipped].any() and latest[~skipped].flatten(1).amax(-1).min() > 0


def test_replan_frames_with_history_beyond_the_interval_render_every_frame():
    assert all(ReplanFrames(every=2, history=3)(t) for t in range(12))
    assert [t for t in range(20) if ReplanFrames(every=8, history=2)(t)] == [0, 7, 8, 15, 16]
    with pytest.raises(ValueError, match="every and history"):
        ReplanFrames(every=0, history=2)


@pytest.mark.parametrize("num_envs", [1, 2])
def test_evaluation_renders_only_replan_frames_and_restores_the_env(monkeypatch, num_envs):
    backbone, policy = backbone_from_config(TINY), _tiny_policy()
    seen = []
    original = SimTaskEnv._step

    def recording_step(self, td):
        out = original(self, td)
        seen.append(self.render_frames)
        return out

    monkeypatch.setattr(SimTaskEnv, "_step", recording_step)
    factory = lambda: SimTaskEnv(CountingBackend(), image_size=32, masks=False, max_episode_steps=10,  # noqa: E731
                                 check_frames=False)
    cfg = EvalConfig(episodes=2, max_episode_steps=10, num_inference_steps=2, num_envs=num_envs)
    result = evaluate_policy(factory, policy, backbone, cfg)
    assert result["render_only_read_frames"] and seen and set(seen) == {ReplanFrames(8, 2)}
    seen.clear()
    off = evaluate_policy(factory, policy, backbone, dataclasses.replace(cfg, render_only_read_frames=False))
    assert not off["render_only_read_frames"] and set(seen) == {None}
    if num_envs == 1:  # an env passed in keeps its own setting; kept rollouts (videos) render every frame
        env = factory()
        evaluate_policy(env, policy, backbone, cfg)
        assert env.render_frames is None
        seen.clear()
        evaluate_policy(env, policy, backbone, cfg, on_rollout=lambda *a: None)
        assert set(seen) == {None}


def _count_robosuite_renders(env, calls):
    """robosuite renders each camera with its own ``sim.render`` call."""
    sim = env.backend.env.sim
    original = sim.render
    sim.render = lambda *a, **k: (calls.append(1), original(*a, **k))[1]
    return len(CAMS)


def _count_maniskill_captures(env, calls):
    """ManiSkill captures all its cameras in one ``capture_sensor_data`` call."""
    base = env.backend.env
    original = base.capture_sensor_data
    base.capture_sensor_data = lambda: (calls.append(1), original())[1]
    return 1


@pytest.mark.slow
@pytest.mark.parametrize("task, count_renders", [("lift", _count_robosuite_renders),
                                                 ("stack_cube", _count_maniskill_captures)])
def test_simulator_renders_only_replan_frames_with_the_same_episode(task, count_renders):
    """The real simulators: the skipped frames cost no render call, and the episode
    (actions, states, the frames that are rendered) is the one of rendering every frame."""
    backbone = backbone_from_config(TINY)
    policy = _tiny_policy(action_dim=TASKS[task].action_dim)
    env = make_env(task, image_size=32, max_episode_steps=40, seed=0)
    env.reset()  # robosuite's first reset may render twice (it turns reflections off, then renders again)
    renders = []
    per_frame = count_renders(env, renders)
    try:
        out = {}
        for lazy in (False, True):
            renders.clear()
            frames = ReplanFrames(every=8, history=2) if lazy else None
            out[lazy] = _rollout(env, policy, backbone, 17, 8, frames)
            out[lazy, "renders"] = len(renders)
    finally:
        env.close()
    every, lazy = out[False], out[True]
    assert torch.equal(lazy["action"], every["action"]) and every["action"].std() > 0
    assert torch.equal(lazy["next", "state"], every["next", "state"])
    read = torch.tensor([ReplanFrames(8, 2)(t) for t in range(1, 18)])
    for cam in CAMS:  # the latest frame of the env's history
        lazy_frames, every_frames = lazy["next", cam, "pixels"][:, -1], every["next", cam, "pixels"][:, -1]
        assert torch.equal(lazy_frames[read], every_frames[read])
        assert not lazy_frames[~read].any() and every_frames[~read].flatten(1).amax(-1).min() > 0
    # reset + 17 steps against reset + the 4 read frames (7, 8, 15, 16)
    assert (out[False, "renders"], out[True, "renders"]) == (per_frame * 18, per_frame * 5)
