"""Simulated tasks (robosuite / ManiSkill3) as TorchRL environments.

>>> from gap_rl.envs import make_env, TASKS
>>> env = make_env("lift", image_size=84, masks=True, seed=0)
>>> td = env.rollout(10)

A task that is not shipped is added with :func:`register_task` (a variant of a shipped
one: ``dataclasses.replace(TASKS["lift"], name=..., ...)``); see :mod:`gap_rl.envs.registry`.

See docs/envs.md for keys, action conventions and measured speeds.
"""

from __future__ import annotations

import os

# Rendering / numba defaults must be in place before mujoco, robosuite or numba load.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"] if os.environ["MUJOCO_GL"] != "glfw" else "egl")
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "gap_rl", "numba"))

from .base import GarbageFrameError, SimTaskEnv  # noqa: E402
from .registry import (  # noqa: E402
    TaskSpecError,
    make_expert,
    register_expert,
    register_task,
    task_spec,
    unregister_task,
)
from .tasks import SHIPPED_TASKS, TASKS, TaskSpec, UnknownTaskError, get_task  # noqa: E402

__all__ = [
    "SHIPPED_TASKS",
    "TASKS",
    "GarbageFrameError",
    "SimTaskEnv",
    "TaskSpec",
    "TaskSpecError",
    "UnknownTaskError",
    "get_task",
    "make_env",
    "make_expert",
    "register_expert",
    "register_task",
    "task_spec",
    "unregister_task",
]


def make_env(
    task: str,
    *,
    image_size: int = 84,
    masks: bool = False,
    max_episode_steps: int | None = None,
    seed: int | None = None,
    device="cpu",
    terminate_on_success: bool = True,
    check_frames: bool = True,
    **sim_options,
) -> SimTaskEnv:
    """Build the TorchRL env of ``task`` (a key of :data:`TASKS`, shipped or registered).

    Extra keyword arguments go to the simulator: for robosuite ``render_speedups``
    (default True: cheap shadows, no multisampling, no reflections), ``shadow_size``,
    ``hard_reset`` (default False) and any ``robosuite.make`` argument; for ManiSkill
    ``robot_uids`` (default: the mesh-less wrist-camera Panda), ``render_backend`` and
    any ``gym.make`` argument.
    """
    spec = get_task(task)
    steps = int(max_episode_steps or spec.max_episode_steps)
    if spec.simulator == "robosuite":
        from .robosuite_env import RobosuiteBackend

        backend = RobosuiteBackend(spec, image_size=image_size, masks=masks, horizon=steps, seed=seed, **sim_options)
    elif spec.simulator == "maniskill":
        from .maniskill_env import ManiSkillBackend

        backend = ManiSkillBackend(spec, image_size=image_size, masks=masks, seed=seed, **sim_options)
    else:  # pragma: no cover - register_task only admits the simulators above
        raise ValueError(f"task {task!r}: unknown simulator {spec.simulator!r}")
    env = SimTaskEnv(
        backend,
        image_size=image_size,
        masks=masks,
        max_episode_steps=steps,
        terminate_on_success=terminate_on_success,
        check_frames=check_frames,
        device=device,
    )
    if seed is not None:
        env.set_seed(seed)
    return env
