"""Task registry: which simulator, cameras and semantic entities each task uses.

:data:`TASKS` is a read-only, live view of the registry: the shipped tasks
(:data:`SHIPPED_TASKS`) plus those added at run time with
:func:`gap_rl.envs.register_task` (:mod:`gap_rl.envs.registry`), which is the one way
to change it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

__all__ = ["PROPRIO_LAYOUTS", "SHIPPED_TASKS", "SIMULATORS", "TASKS", "TaskSpec", "UnknownTaskError", "get_task"]

#: simulators :func:`gap_rl.envs.make_env` has a backend for.
SIMULATORS = ("robosuite", "maniskill")

#: what ``"observation"`` can hold (:attr:`TaskSpec.proprio`).
PROPRIO_LAYOUTS = ("ee", "ee_joints")


def _frozen(d: dict) -> Mapping:
    return MappingProxyType(dict(d))


@dataclass(frozen=True)
class TaskSpec:
    """Static description of one task.

    Attributes:
        name: our task name (key of :data:`TASKS`; letters, digits, ``_ . -``).
        simulator: one of :data:`SIMULATORS` (``"robosuite"``, ``"maniskill"``).
        sim_id: the simulator's environment id.
        cameras: our camera name -> simulator camera name; ``"agentview"`` and
            ``"wrist"`` are required (the policies read both), agent view first.
        entities: entity names in mask order; ``"robot"`` is always first.
        entity_sources: entity -> simulator names that make up the entity (robosuite
            instance names, ManiSkill actor names). ``"robot"`` is resolved from the
            simulator's robot model and is not listed here.
        max_episode_steps: default episode limit (robomimic: 400, tool hang 700).
        action_dim: size of the action vector (all in [-1, 1]).
        proprio_dim: size of ``"observation"``.
        proprio: what ``"observation"`` holds (:data:`PROPRIO_LAYOUTS`): ``"ee"``, the
            end-effector position (3), its quaternion xyzw (4) and the two finger joints
            (2); ``"ee_joints"``, that followed by the arm's joint positions (Panda: 7),
            the state that an absolute joint-target action (ManiSkill's ``pd_joint_pos``)
            is a target for.
        table_color: RGBA for the table top, or ``None`` for the simulator's default.
        sim_kwargs: extra keyword arguments for the simulator constructor
            (``robosuite.make`` / ``gym.make``), e.g. ``{"robots": "IIWA"}``.
        camera_fov: our camera name -> vertical field of view in radians, replacing the
            simulator's for that camera (ManiSkill only); the camera keeps its pose, so a
            narrower field of view zooms in on what it looks at.

    A variant of a task is ``dataclasses.replace(TASKS["lift"], name=..., ...)``;
    :func:`gap_rl.envs.register_task` checks a spec before it enters the registry.
    """

    name: str
    simulator: str
    sim_id: str
    cameras: Mapping[str, str]
    entities: tuple[str, ...]
    entity_sources: Mapping[str, tuple[str, ...]]
    max_episode_steps: int
    action_dim: int
    proprio_dim: int = 9
    proprio: str = "ee"
    table_color: tuple[float, float, float, float] | None = None
    sim_kwargs: Mapping[str, object] = field(default_factory=lambda: _frozen({}))
    camera_fov: Mapping[str, float] = field(default_factory=lambda: _frozen({}))

    @property
    def num_entities(self) -> int:
        return len(self.entities)


_RS_CAMS = _frozen({"agentview": "agentview", "wrist": "robot0_eye_in_hand"})
_MS_CAMS = _frozen({"agentview": "base_camera", "wrist": "hand_camera"})
WHITE = (1.0, 1.0, 1.0, 1.0)


def _rs(name, sim_id, entities, sources, steps=400, **kw):
    return TaskSpec(
        name=name,
        simulator="robosuite",
        sim_id=sim_id,
        cameras=_RS_CAMS,
        entities=("robot",) + tuple(entities),
        entity_sources=_frozen(sources),
        max_episode_steps=steps,
        action_dim=7,
        **kw,
    )


def _ms(name, sim_id, entities, steps, action_dim=8, **kw):
    return TaskSpec(
        name=name,
        simulator="maniskill",
        sim_id=sim_id,
        cameras=_MS_CAMS,
        entities=("robot",) + tuple(entities),
        entity_sources=_frozen({e: (e,) for e in entities}),
        max_episode_steps=steps,
        action_dim=action_dim,
        **kw,
    )


#: the tasks this package ships (never changes).
SHIPPED_TASKS: Mapping[str, TaskSpec] = _frozen(
    {
        t.name: t
        for t in [
            _rs("lift", "Lift", ["cube"], {"cube": ("cube",)}),
            _rs("lift_white", "Lift", ["cube"], {"cube": ("cube",)}, table_color=WHITE),
            _rs("can", "PickPlaceCan", ["can"], {"can": ("Can",)}),
            _rs("square", "NutAssemblySquare", ["square_nut"], {"square_nut": ("SquareNut",)}),
            _rs(
                "tool_hang",
                "ToolHang",
                ["tool", "frame", "stand"],
                {"tool": ("tool",), "frame": ("frame",), "stand": ("stand",)},
                steps=700,
            ),
            # ManiSkill limits cover the motion-planning solutions (~70-120 steps).
            _ms("stack_cube", "StackCube-v1", ["cubeA", "cubeB"], 250),
            # the same task with the arm's joint positions in the proprio: the policy then
            # sees the state its pd_joint_pos targets are set against
            _ms("stack_cube_joints", "StackCube-v1", ["cubeA", "cubeB"], 250, proprio="ee_joints", proprio_dim=16),
            # the same task driven by end-effector deltas (pd_ee_delta_pose: 3 position and 3
            # axis-angle entries, 0.1 m / 0.1 rad at +-1, then the gripper), relative to where
            # the hand is; the experts' joint plans are converted to it
            _ms(
                "stack_cube_ee", "StackCube-v1", ["cubeA", "cubeB"], 250, action_dim=7,
                sim_kwargs=_frozen({"control_mode": "pd_ee_delta_pose"}),
            ),
            # stack_cube_ee with the agent-view camera zoomed in (90 deg -> 0.8 rad field of
            # view, same pose): the cubes ~2.3x wider in the frame
            _ms(
                "stack_cube_ee_zoom", "StackCube-v1", ["cubeA", "cubeB"], 250, action_dim=7,
                sim_kwargs=_frozen({"control_mode": "pd_ee_delta_pose"}), camera_fov=_frozen({"agentview": 0.8}),
            ),
            _ms("pick_cube", "PickCube-v1", ["cube"], 200),
            _ms("place_sphere", "PlaceSphere-v1", ["sphere", "bin"], 250),
            _ms("place_sphere_white", "PlaceSphere-v1", ["sphere", "bin"], 250, table_color=WHITE),
        ]
    }
)

# The registry itself: only gap_rl.envs.registry writes to it.
_REGISTRY: dict[str, TaskSpec] = dict(SHIPPED_TASKS)
#: every task :func:`gap_rl.envs.make_env` can build: a read-only view that follows the
#: registry, so tasks registered later appear in it (and in ``from ... import TASKS``).
TASKS: Mapping[str, TaskSpec] = MappingProxyType(_REGISTRY)


class UnknownTaskError(ValueError):
    """A task name that is neither shipped nor registered."""


def get_task(name: str, *, asked_by: str | None = None) -> TaskSpec:
    """The spec of task ``name`` (shipped or registered), or an error listing the known names.

    ``asked_by`` (a config key or a function name) prefixes the error, so the user sees where
    the unknown name came from.
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        where = f"{asked_by}: " if asked_by else ""
        raise UnknownTaskError(f"{where}unknown task {name!r}; known tasks: {sorted(_REGISTRY)}") from None
