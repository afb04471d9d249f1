"""ManiSkill experts: ManiSkill's own motion-planning solutions, run on a state-only twin
of the env from the current simulator state; the planned ``pd_joint_pos`` actions are
then replayed open loop on the real env.

A task whose env uses another control mode (``TaskSpec.sim_kwargs["control_mode"]``,
e.g. ``stack_cube_ee``'s ``pd_ee_delta_pose``) gets the plan converted first: ManiSkill's
``from_pd_joint_pos`` tracks the planned joint targets closed loop on a second twin in
that control mode, and the actions it sends there are what the real env replays."""

from __future__ import annotations

import numpy as np
import torch

from gap_rl.envs.experts.base import Expert
from gap_rl.envs.maniskill_env import JOINT_TARGET_MODE

#: the control mode ManiSkill's motion-planning solutions emit.
PLAN_CONTROL_MODE = JOINT_TARGET_MODE

_SOLVERS = {
    "StackCube-v1": "solveStackCube",
    "PickCube-v1": "solvePickCube",
    "PlaceSphere-v1": "solvePlaceSphere",
}


class _PlanRecorder:
    """Wraps the twin env for a solution: ``reset`` is a no-op (the twin already holds
    the real env's state) and every ``step`` action is recorded."""

    def __init__(self, env):
        self.env = env
        self.actions: list[np.ndarray] = []
        self.last_info = {}

    @property
    def unwrapped(self):
        return self.env.unwrapped

    def reset(self, seed=None, options=None):
        return self.env.unwrapped.get_obs(), {}

    def step(self, action):
        self.actions.append(np.asarray(action, dtype=np.float64).reshape(-1).copy())
        out = self.env.unwrapped.step(action)
        self.last_info = out[-1]
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


class ManiSkillMotionPlanningExpert(Expert):
    """Runs ``mani_skill.examples.motionplanning.panda.solutions`` on a state-only twin.

    ``reset(td)`` copies the real env's simulator state into the twin, runs the
    solution there and keeps its ``pd_joint_pos`` actions (converted to the real env's
    control mode on a second twin when that differs); ``act`` replays them (normalised
    to our [-1, 1] action) and then holds still. ``planned_success`` tells whether the
    plan (after conversion, when there is one) succeeded on its twin.
    """

    def __init__(self, env, max_plan_tries: int = 1):
        super().__init__(env)
        import gymnasium as gym
        from mani_skill.examples.motionplanning.panda import solutions

        backend = env.backend
        self.backend = backend
        self.solve = getattr(solutions, _SOLVERS[backend.spec.sim_id])
        kwargs = dict(backend.make_kwargs)
        kwargs.update(obs_mode="state", render_backend="none")
        kwargs.pop("sensor_configs", None)
        self.twin = self._make_twin(gym, dict(kwargs, control_mode=PLAN_CONTROL_MODE))
        # the env the plan is converted on: same control mode as the real env
        self.convert_twin = None
        if self.backend.control_mode != PLAN_CONTROL_MODE:
            self.convert_twin = self._make_twin(gym, kwargs)
        self.actions: list[np.ndarray] = []
        self.planned_success = False

    def _make_twin(self, gym, kwargs):
        twin = gym.make(self.backend.spec.sim_id, **kwargs)
        twin.unwrapped.reset(seed=0)
        if self.backend.robot_uid != "panda_wristcam":
            from gap_rl.envs.maniskill_env import _patch_table_scene_init

            _patch_table_scene_init(twin.unwrapped)
        return twin

    def _sync(self, twin) -> None:
        """Put ``twin`` in the real env's current simulator state."""
        twin.unwrapped.reset(seed=0)
        twin.unwrapped.set_state_dict(self.backend.env.get_state_dict())

    def _convert(self, plan: list[np.ndarray]) -> tuple[list[np.ndarray], dict]:
        """The actions that track ``plan`` (``pd_joint_pos``) in the real env's control
        mode, from the real env's current state, and the last step's info."""
        from mani_skill.trajectory.utils.actions.conversion import from_pd_joint_pos

        self._sync(self.twin)
        self._sync(self.convert_twin)
        rec = _PlanRecorder(self.convert_twin)
        info = from_pd_joint_pos(self.backend.control_mode, np.asarray(plan), self.twin.unwrapped, rec)
        return rec.actions, info

    def reset(self, td):
        self._sync(self.twin)
        rec = _PlanRecorder(self.twin)
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            try:
                self.solve(rec, seed=None, debug=False, vis=False)
            except Exception as e:  # noqa: BLE001 - a failed plan is a failed demo, not a crash
                self.plan_error = repr(e)
        raw_actions, info = rec.actions, rec.last_info
        if self.convert_twin is not None and raw_actions:
            raw_actions, info = self._convert(raw_actions)
        self.planned_success = bool(info.get("success", torch.zeros(1)).reshape(-1)[0]) if info else False
        self.actions = [self.backend.from_sim_action(a) for a in raw_actions]
        self.i = 0

    def _hold_still(self) -> np.ndarray:
        """Our action that keeps the arm where it is, with the plan's last gripper command
        (the backend's still action, gripper open, when there is no plan)."""
        if self.actions:
            return self.backend.hold_action(self.actions[-1])
        return self.backend.still_action()

    def act(self, td) -> torch.Tensor:
        a = self.actions[self.i] if self.i < len(self.actions) else self._hold_still()
        self.i += 1
        return torch.as_tensor(a, dtype=torch.float32)
