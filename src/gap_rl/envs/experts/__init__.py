"""Scripted experts with privileged simulator state.

robosuite tasks: waypoint controllers on the OSC_POSE delta action
(:mod:`~gap_rl.envs.experts.robosuite_waypoints`; Tool Hang in
:mod:`~gap_rl.envs.experts.tool_hang`). ManiSkill tasks: ManiSkill's own motion-planning
solutions replayed open loop (:mod:`~gap_rl.envs.experts.maniskill`).

>>> expert = make_expert("lift", env)
>>> traj, success = run_episode(env, expert, seed=0)
"""

from __future__ import annotations

from gap_rl.envs.experts.base import Expert, run_episode
from gap_rl.envs.experts.maniskill import ManiSkillMotionPlanningExpert
from gap_rl.envs.experts.robosuite_waypoints import CanExpert, LiftExpert, SquareExpert
from gap_rl.envs.experts.tool_hang import ToolHangExpert

__all__ = ["CanExpert", "Expert", "LiftExpert", "ManiSkillMotionPlanningExpert", "SquareExpert", "ToolHangExpert",
           "make_expert", "run_episode"]

_ROBOSUITE_EXPERTS = {
    "Lift": LiftExpert,
    "PickPlaceCan": CanExpert,
    "NutAssemblySquare": SquareExpert,
    "ToolHang": ToolHangExpert,
}


def make_expert(task: str, env) -> Expert:
    """Scripted expert for ``task`` acting in ``env`` (an env from :func:`make_env`)."""
    from gap_rl.envs import get_task

    spec = get_task(task)
    if spec.simulator == "robosuite":
        return _ROBOSUITE_EXPERTS[spec.sim_id](env)
    return ManiSkillMotionPlanningExpert(env)
