"""ManiSkill experts: ManiSkill's own motion-planning solutions, run on a state-only twin
of the env from the current simulator state; the planned ``pd_joint_pos`` actions are
then replayed open loop on the real env."""

from __future__ import annotations

import numpy as np
import torch

from gap_rl.envs.experts.base import Expert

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
    solution there and keeps its ``pd_joint_pos`` actions; ``act`` replays them
    (normalised to our [-1, 1] action) and then holds the last one.
    ``planned_success`` tells whether the plan succeeded on the twin.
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
        self.twin = gym.make(backend.spec.sim_id, **kwargs)
        self.twin.unwrapped.reset(seed=0)
        if backend.robot_uid != "panda_wristcam":
            from gap_rl.envs.maniskill_env import _patch_table_scene_init

            _patch_table_scene_init(self.twin.unwrapped)
        self.actions: list[np.ndarray] = []
        self.planned_success = False

    def reset(self, td):
        real = self.backend.env
        twin = self.twin.unwrapped
        twin.reset(seed=0)
        twin.set_state_dict(real.get_state_dict())
        rec = _PlanRecorder(self.twin)
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            try:
                self.solve(rec, seed=None, debug=False, vis=False)
            except Exception as e:  # noqa: BLE001 - a failed plan is a failed demo, not a crash
                self.plan_error = repr(e)
        info = rec.last_info
        self.planned_success = bool(info.get("success", torch.zeros(1)).reshape(-1)[0]) if info else False
        self.actions = [self.backend.from_sim_action(a) for a in rec.actions]
        self.i = 0

    def act(self, td) -> torch.Tensor:
        if not self.actions:
            raw = self.backend.env.agent.robot.get_qpos()[0, :7].cpu().numpy()
            self.actions = [self.backend.from_sim_action(np.r_[raw, 1.0])]
        a = self.actions[min(self.i, len(self.actions) - 1)]
        self.i += 1
        return torch.as_tensor(a, dtype=torch.float32)
