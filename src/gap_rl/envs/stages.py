"""Task stages: the steps on the way to success that an episode reached.

Success is one bit per episode, so two policies that both fail every episode look the
same. A task's stages (the object grasped, lifted, brought over its goal, ...) grade
the failures: :class:`SimTaskEnv` writes ``("stages", name)`` (bool ``[1]``) for each
stage, raised at the first step the stage holds and kept raised for the rest of the
episode, and the evaluation records which stages each episode reached.

A stage's check reads the simulator: for robosuite the task env itself
(``robosuite.make``'s env), for ManiSkill the dict of its ``evaluate()``, which the
ManiSkill tasks fill with their own stage flags. A check also sees which stages were
reached before (``reached``), so a stage can require an earlier one (the frame upright
*while held*, after it was grasped). The stages of a task are those of its simulator
environment (:attr:`TaskSpec.sim_id`), so variants of a task share them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
import torch

from .tasks import TaskSpec

__all__ = ["Stage", "StageTracker", "grasping", "stage_flags", "stage_names", "stages_for"]


@dataclass(frozen=True)
class Stage:
    """``name`` holds when ``check(source, reached)`` is True (see the module docstring)."""

    name: str
    check: Callable[[Any, Mapping[str, bool]], bool]


class StageTracker:
    """The stages of one episode, each raised at its first step and kept raised."""

    def __init__(self, stages: tuple[Stage, ...]):
        names = [s.name for s in stages]
        if len(set(names)) != len(names):
            raise ValueError(f"stage names must be unique, got {names}")
        self.stages = tuple(stages)
        self.reached: dict[str, bool] = dict.fromkeys(names, False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.reached)

    def reset(self) -> None:
        self.reached = dict.fromkeys(self.reached, False)

    def update(self, source) -> np.ndarray:
        """Check the stages not yet reached against ``source``, in order (a stage reached
        now counts for the stages after it); returns the flags, bool ``[S]``."""
        for stage in self.stages:
            if not self.reached[stage.name] and stage.check(source, self.reached):
                self.reached[stage.name] = True
        return self.flags()

    def flags(self) -> np.ndarray:
        return np.fromiter(self.reached.values(), dtype=bool, count=len(self.reached))


# ---------------------------------------------------------------- robosuite
def grasping(rs, obj) -> bool:
    """Whether the robot's gripper holds ``obj`` (a robosuite object or its geom names)."""
    return bool(rs._check_grasp(gripper=rs.robots[0].gripper, object_geoms=obj))


def _body_pos(rs, body_id: int) -> np.ndarray:
    return np.asarray(rs.sim.data.body_xpos[body_id])


def _table_z(rs) -> float:
    return float(rs.table_offset[2])


def _can(rs):
    return rs.objects[rs.object_id]


def _can_pos(rs) -> np.ndarray:
    return _body_pos(rs, rs.obj_body_id[_can(rs).name])


def _nut_pos(rs) -> np.ndarray:
    return _body_pos(rs, rs.obj_body_id[rs.nuts[0].name])


def _lifted_while_held(rs, obj, floor_z: float, height: float) -> bool:
    """``obj`` held with its body more than ``height`` above ``floor_z``."""
    return grasping(rs, obj) and _body_pos(rs, rs.obj_body_id[obj.name])[2] > floor_z + height


def _tool_hang_geom_z(rs, name: str) -> float:
    return float(rs.sim.data.geom_xpos[rs.sim.model.geom_name2id(name)][2])


def _frame_upright(rs, reached) -> bool:
    """The frame's post within 10 degrees of vertical while held, after it was grasped."""
    body = rs.obj_body_id["frame"]
    post = np.asarray(rs.sim.data.body_xmat[body]).reshape(3, 3)[:, 2]
    return reached["frame_grasped"] and post[2] > np.cos(np.deg2rad(10)) and grasping(rs, rs.frame)


_ROBOSUITE: dict[str, tuple[Stage, ...]] = {
    "Lift": (Stage("cube_grasped", lambda rs, _: grasping(rs, rs.cube)),),
    "PickPlaceCan": (
        Stage("can_grasped", lambda rs, _: grasping(rs, _can(rs))),
        # held with its centre 11 cm over the floor of its bin, 5 cm over where it rests
        Stage("can_lifted", lambda rs, _: _lifted_while_held(rs, _can(rs), rs.bin1_pos[2], 0.11)),
        # over the can's quadrant of the goal bin, at any height (robosuite's own
        # quadrant test, with the height test made to pass)
        Stage("can_over_goal", lambda rs, _: not rs.not_in_bin(np.r_[_can_pos(rs)[:2], rs.bin2_pos[2] + 0.05],
                                                              rs.object_id)),
    ),
    "NutAssemblySquare": (
        Stage("nut_grasped", lambda rs, _: grasping(rs, rs.nuts[0])),
        # held with its centre 5 cm over the table, 4 cm over where it rests
        Stage("nut_lifted", lambda rs, _: _lifted_while_held(rs, rs.nuts[0], _table_z(rs), 0.05)),
        # the nut's centre within robosuite's on-peg distance (3 cm in x and y) of the
        # square peg, at any height
        Stage("nut_over_peg", lambda rs, _: bool(rs.on_peg(np.r_[_nut_pos(rs)[:2], _table_z(rs)], 0))),
    ),
    "ToolHang": (
        # grasped with its grip 4 cm off the table (a grasp that lifts it)
        Stage("frame_grasped", lambda rs, _: grasping(rs, rs.frame)
              and _tool_hang_geom_z(rs, "frame_grip_frame") > _table_z(rs) + 0.04),
        Stage("frame_upright", _frame_upright),
        Stage("frame_inserted", lambda rs, _: bool(rs._check_frame_assembled())),
        Stage("tool_grasped", lambda rs, _: grasping(rs, rs.tool)
              and _tool_hang_geom_z(rs, "tool_grip_g0") > _table_z(rs) + 0.04),
        Stage("tool_hung", lambda rs, _: bool(rs._check_tool_on_frame())),
    ),
}


# ---------------------------------------------------------------- ManiSkill
def _info_flag(key: str) -> Callable[[Mapping, Mapping[str, bool]], bool]:
    def check(info, _reached) -> bool:
        if key not in info:
            raise KeyError(f"ManiSkill evaluate() has no {key!r} (keys: {sorted(info)}); the stage needs it")
        return bool(np.asarray(info[key].cpu() if hasattr(info[key], "cpu") else info[key]).reshape(-1)[0])

    return check


_MANISKILL: dict[str, tuple[Stage, ...]] = {
    "StackCube-v1": (Stage("cubeA_grasped", _info_flag("is_cubeA_grasped")),
                     Stage("cubeA_on_cubeB", _info_flag("is_cubeA_on_cubeB"))),
    "PickCube-v1": (Stage("cube_grasped", _info_flag("is_grasped")),
                    Stage("cube_at_goal", _info_flag("is_obj_placed"))),
    "PlaceSphere-v1": (Stage("sphere_grasped", _info_flag("is_obj_grasped")),
                       Stage("sphere_on_bin", _info_flag("is_obj_on_bin"))),
}

_BY_SIMULATOR = {"robosuite": _ROBOSUITE, "maniskill": _MANISKILL}


def stages_for(spec: TaskSpec) -> tuple[Stage, ...]:
    """The stages of ``spec``'s simulator environment; ``()`` for one without any."""
    return _BY_SIMULATOR.get(spec.simulator, {}).get(spec.sim_id, ())


def stage_names(spec: TaskSpec) -> tuple[str, ...]:
    return tuple(s.name for s in stages_for(spec))


def stage_flags(td, names) -> torch.Tensor:
    """The ``("stages", name)`` entries of ``td`` for ``names`` side by side: bool ``[..., S]``."""
    return torch.cat([td["stages", name] for name in names], dim=-1)
