"""Scripted experts: one short successful episode per simulator, and Tool Hang's."""

import numpy as np
import pytest
import torch

from gap_rl.envs import make_env
from gap_rl.envs.experts import ToolHangExpert, make_expert, run_episode


@pytest.mark.slow
@pytest.mark.parametrize("task", ["lift", "stack_cube", "stack_cube_ee"])
def test_scripted_episode_succeeds(task):
    env = make_env(task, image_size=64, masks=True)
    try:
        expert = make_expert(task, env)
        traj, success = run_episode(env, expert, seed=1)
    finally:
        env.close()
    assert success
    n = traj.shape[0]
    assert 10 < n <= env.max_episode_steps
    assert traj["next", "done"][-1].item() and traj["next", "terminated"][-1].item()
    assert traj["action"].dtype == torch.float32 and traj["action"].abs().max() <= 1.0
    assert ("agentview", "masks") in traj.keys(include_nested=True)
    assert traj["state"].shape[0] == n
    if task == "stack_cube_ee":
        # past its plan a delta-controlled expert holds still: zero motion, last gripper command
        expert.i = len(expert.actions)
        hold = expert.act(None)
        assert torch.equal(hold[:-1], torch.zeros(6)) and hold[-1].item() == expert.actions[-1][-1]


def test_make_expert_unknown_task():
    with pytest.raises(ValueError):
        make_expert("nope", env=None)


# ---------------------------------------------------------------------------
# Tool Hang
# ---------------------------------------------------------------------------
# Cross-sections (cm) in the vertical plane through the frame's bar, from robosuite's
# tool_hang.py (frame_thickness 0.75, hook_height 1.2; tool hole 1: 8 boxes centred
# 1.293 from the axis, 0.323 half thick radially -> flats 0.97 from the axis, outer
# radius 1.75, height 0.7). Bar coordinates: along = from the bar's hook end toward the
# post, up = above the bar's centre line.
_BAR = (0.0, 50.0, -0.375, 0.375)  # along0, along1, up0, up1
_HOOK = (0.0, 0.75, 0.375, 1.575)
_FLAT, _OUTER, _HALF_HEIGHT = 0.97, 1.75, 0.35


def _ring_clearance(tilt_deg, along, up):
    """Least distance (cm) from the hole's ring (flat-to-flat section through its axis,
    tilted ``tilt_deg`` with its top toward the post) to the bar and hook; < 0 overlaps."""
    t = np.deg2rad(tilt_deg)
    axis = np.array([np.cos(t), -np.sin(t)])
    radial = np.array([np.sin(t), np.cos(t)])
    r = np.r_[np.linspace(_FLAT, _OUTER, 12), -np.linspace(_FLAT, _OUTER, 12)]
    k = np.linspace(-_HALF_HEIGHT, _HALF_HEIGHT, 9)
    pts = np.array([along, up]) + k[:, None, None] * axis + r[None, :, None] * radial
    a, v = pts[..., 0].ravel(), pts[..., 1].ravel()
    best = np.inf
    for a0, a1, v0, v1 in (_BAR, _HOOK):
        da = np.maximum(np.maximum(a0 - a, a - a1), 0.0)
        dv = np.maximum(np.maximum(v0 - v, v - v1), 0.0)
        d = np.hypot(da, dv)
        d[(a >= a0) & (a <= a1) & (v >= v0) & (v <= v1)] = -1.0
        best = min(best, float(d.min()))
    return best


def _path_clearance(path, steps_per_cm=40):
    worst = np.inf
    for p, q in zip(path[:-1], path[1:]):
        p, q = np.asarray(p, float), np.asarray(q, float)
        n = int(max(abs(q[0] - p[0]), np.linalg.norm(q[1:] - p[1:]) * steps_per_cm, 1)) * 2
        for f in np.linspace(0.0, 1.0, n + 1):
            worst = min(worst, _ring_clearance(*(p + f * (q - p))))
    return worst


def test_level_ring_cannot_pass_the_hook():
    # hook + bar end are 1.95 cm tall, the hole 1.94 cm across its flats
    assert _path_clearance([(0.0, -1.5, 0.6), (0.0, 1.5, 0.6)]) < 0.0


def test_tool_hang_thread_path_clears_the_hook():
    path = ToolHangExpert.thread_path
    assert _ring_clearance(*path[0]) > 0.5  # starts well clear, outside the bar's end
    assert path[0][1] < 0.0 and path[-1][1] > 2.0  # ends past the hook (0.75 cm long)
    assert path[-1][0] == 0.0  # level at the end
    assert _path_clearance(path) >= 0.15  # >= 1.5 mm all the way


@pytest.mark.slow
def test_tool_hang_expert_succeeds():
    """Whole phase machine on one seed (~500 of 700 steps): every stage, env success."""
    env = make_env("tool_hang", image_size=32, masks=False)
    try:
        expert = make_expert("tool_hang", env)
        assert isinstance(expert, ToolHangExpert)
        traj, success = run_episode(env, expert, seed=0)
    finally:
        env.close()
    assert success
    assert all(env.stages_reached.values()), env.stages_reached
    assert traj.shape[0] < env.max_episode_steps
    assert traj["action"].abs().max() <= 1.0
    phases = [name for name, _ in expert.phase_log]
    assert phases.index("frame_insert") < phases.index("tool_pregrasp") < phases.index("tool_thread")


@pytest.mark.slow
def test_square_expert_grasps_the_handle_on_seed_7():
    """Seed 7 used to fail: a fast descent let the hand drift ~1 cm and the fingertips
    landed on the nut's ring instead of around its handle."""
    env = make_env("square", image_size=32, masks=False)
    try:
        traj, success = run_episode(env, make_expert("square", env), seed=7)
    finally:
        env.close()
    assert success and traj.shape[0] < env.max_episode_steps
