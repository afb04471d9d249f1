"""Scripted experts: one short successful episode per simulator."""

import pytest
import torch

from gap_rl.envs import make_env
from gap_rl.envs.experts import make_expert, run_episode


@pytest.mark.slow
@pytest.mark.parametrize("task", ["lift", "stack_cube"])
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


def test_make_expert_unknown_task():
    with pytest.raises(ValueError):
        make_expert("nope", env=None)
