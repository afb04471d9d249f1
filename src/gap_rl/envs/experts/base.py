"""The expert interface, the OSC_POSE action scales and the episode runner."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import step_mdp

POS_SCALE = 0.05  # OSC_POSE: action 1.0 = 5 cm
ROT_SCALE = 0.5  # OSC_POSE: action 1.0 = 0.5 rad
OPEN, CLOSE = -1.0, 1.0


class Expert:
    """Base class: ``reset(td)`` at the start of an episode, ``act(td)`` each step."""

    def __init__(self, env):
        self.env = env

    def reset(self, td: TensorDictBase) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def act(self, td: TensorDictBase) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError


def run_episode(env, expert: Expert, seed: int | None = None, max_steps: int | None = None):
    """Roll ``expert`` out in ``env`` for one episode.

    Returns ``(trajectory, success)``: the trajectory is stacked over time in
    ``env.rollout`` format (root = step t, ``"next"`` = step t+1) and ``success`` is
    whether any step reached the task's success condition.
    """
    if seed is not None:
        env.set_seed(seed)
    td = env.reset()
    expert.reset(td)
    steps = []
    limit = max_steps or env.max_episode_steps
    for _ in range(limit):
        td["action"] = expert.act(td).to(env.device)
        td = env.step(td)
        steps.append(td.clone())
        if td["next", "done"].any():
            break
        td = step_mdp(td, exclude_action=True)
    traj = torch.stack(steps, 0)
    success = bool(traj["next", "success"].any())
    return traj, success
