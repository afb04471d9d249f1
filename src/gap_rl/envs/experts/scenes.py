"""Scenes without an expert: one reset frame per seed, for GAP's action-free pre-training.

GAP reads only frames and their segmentation masks, so a task's own resets are a proxy
that costs a reset and one render per scene (about 0.15 s for ManiSkill StackCube on a CPU),
where a scripted demo costs seconds and gives one placement of the objects however long
it is. A scene is stored like a one-step demo: the reset observation, the action that holds
the robot still (gripper open) and the step after it. Its "success" says nothing; every scene
is kept, and a file of scenes says so (``env_args["gap_rl"]["frames"] == "resets"``) so that
no policy trains on its actions (:func:`gap_rl.loops.datasets.require_actions`).
"""

from __future__ import annotations

import torch

from gap_rl.envs.experts.base import Expert, run_episode


class HoldStill(Expert):
    """Keeps the arm where it is, gripper open (``Backend.still_action``): the one action of a scene."""

    def reset(self, td) -> None:
        pass

    def act(self, td) -> torch.Tensor:
        return torch.as_tensor(self.env.backend.still_action())


def run_scene(env, expert: Expert, seed: int | None = None):
    """``(trajectory [1], True)``: the reset at ``seed`` and one still step, always kept."""
    trajectory, _ = run_episode(env, expert, seed, max_steps=1)
    return trajectory, True
