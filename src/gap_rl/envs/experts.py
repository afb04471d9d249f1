"""Scripted experts with privileged simulator state.

robosuite tasks: waypoint controllers on the OSC_POSE delta action (they read object
poses from ``env.backend.env.sim``). ManiSkill tasks: ManiSkill's own motion-planning
solutions, run on a state-only twin of the env from the current simulator state; the
planned ``pd_joint_pos`` actions are then replayed open loop on the real env.

>>> expert = make_expert("lift", env)
>>> traj, success = run_episode(env, expert, seed=0)
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDictBase
from torchrl.envs.utils import step_mdp

__all__ = ["make_expert", "run_episode", "Expert"]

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


# ---------------------------------------------------------------------------
# robosuite waypoint experts
# ---------------------------------------------------------------------------
def _yaw_rotation(yaw: float) -> Rotation:
    return Rotation.from_euler("z", yaw)


def _wrap_half_turn(angle: float) -> float:
    """Angle modulo pi into [-pi/2, pi/2) (a parallel gripper is symmetric under pi)."""
    return (angle + np.pi / 2) % np.pi - np.pi / 2


class _RobosuiteWaypointExpert(Expert):
    """Phase machine over OSC_POSE deltas. Subclasses define ``_plan``.

    A phase is ``(name, target_fn, gripper, done_fn)``: ``target_fn()`` gives the eef
    target position (world) and the phase ends when ``done_fn()`` holds (or after its
    step budget).
    """

    pos_gain = 1.0
    rot_gain = 1.0

    def __init__(self, env):
        super().__init__(env)
        self.rs = env.backend.env
        self.sim = self.rs.sim

    # privileged reads ------------------------------------------------------
    def eef_pos(self) -> np.ndarray:
        sid = self.rs.robots[0].eef_site_id["right"]
        return np.array(self.sim.data.site_xpos[sid])

    def eef_rot(self) -> Rotation:
        sid = self.rs.robots[0].eef_site_id["right"]
        return Rotation.from_matrix(np.array(self.sim.data.site_xmat[sid]).reshape(3, 3))

    def _bid(self, body) -> int:
        return body if isinstance(body, (int, np.integer)) else self.sim.model.body_name2id(body)

    def body_pos(self, body) -> np.ndarray:
        return np.array(self.sim.data.body_xpos[self._bid(body)])

    def body_rot(self, body) -> Rotation:
        return Rotation.from_matrix(np.array(self.sim.data.body_xmat[self._bid(body)]).reshape(3, 3))

    # control ---------------------------------------------------------------
    def _pose_action(self, target_pos, target_rot: Rotation | None, gripper: float, max_speed=1.0) -> np.ndarray:
        a = np.zeros(7, dtype=np.float32)
        err = np.asarray(target_pos) - self.eef_pos()
        a[:3] = np.clip(self.pos_gain * err / POS_SCALE, -max_speed, max_speed)
        if target_rot is not None:
            rot_err = (target_rot * self.eef_rot().inv()).as_rotvec()
            a[3:6] = np.clip(self.rot_gain * rot_err / ROT_SCALE, -1.0, 1.0)
        a[6] = gripper
        return a

    def reset(self, td):
        self.t = 0
        self.phase = 0
        self.phase_t = 0
        self.home_rot = self.eef_rot()
        self.phases = self._plan()

    def act(self, td) -> torch.Tensor:
        while self.phase < len(self.phases):
            name, fn, budget = self.phases[self.phase]
            action, done = fn()
            if done or self.phase_t >= budget:
                self.phase += 1
                self.phase_t = 0
                continue
            self.phase_t += 1
            self.t += 1
            return torch.as_tensor(action, dtype=torch.float32)
        self.t += 1
        return torch.as_tensor(self._pose_action(self.eef_pos(), self.home_rot, self._last_gripper), dtype=torch.float32)

    _last_gripper = OPEN

    def _goto(self, target_fn, gripper, tol=0.01, rot_fn=None, rot_tol=None, max_speed=1.0):
        """Phase body: move to ``target_fn()``, done within ``tol`` (and ``rot_tol``)."""

        def fn():
            target = target_fn()
            rot = rot_fn() if rot_fn is not None else self.home_rot
            self._last_gripper = gripper
            done = np.linalg.norm(target - self.eef_pos()) < tol
            if rot_tol is not None:
                done = done and np.linalg.norm((rot * self.eef_rot().inv()).as_rotvec()) < rot_tol
            return self._pose_action(target, rot, gripper, max_speed), done

        return fn

    def _hold(self, gripper, steps, rot_fn=None):
        """Phase body: stay put with the gripper command for ``steps`` steps."""
        box = {}

        def fn():
            if "pos" not in box or self.phase_t == 0:
                box["pos"] = self.eef_pos()
            self._last_gripper = gripper
            rot = rot_fn() if rot_fn is not None else self.home_rot
            return self._pose_action(box["pos"], rot, gripper), self.phase_t >= steps

        return fn


class LiftExpert(_RobosuiteWaypointExpert):
    def _plan(self):
        cube = lambda: self.body_pos(self.rs.cube.root_body)  # noqa: E731
        return [
            ("above", self._goto(lambda: cube() + [0, 0, 0.08], OPEN, tol=0.015), 40),
            ("descend", self._goto(lambda: cube() + [0, 0, -0.005], OPEN, tol=0.008, max_speed=0.6), 30),
            ("grasp", self._hold(CLOSE, 8), 10),
            ("lift", self._goto(lambda: cube() * [1, 1, 0] + [0, 0, 1.05], CLOSE, tol=0.01), 80),
        ]


class CanExpert(_RobosuiteWaypointExpert):
    def _plan(self):
        rs = self.rs
        can = lambda: self.body_pos(rs.obj_body_id["Can"])  # noqa: E731
        goal = np.array(rs.target_bin_placements[rs.object_id])
        carry_z = goal[2] + 0.25
        return [
            ("above", self._goto(lambda: can() + [0, 0, 0.10], OPEN, tol=0.015), 60),
            ("descend", self._goto(lambda: can() + [0, 0, 0.0], OPEN, tol=0.008, max_speed=0.6), 40),
            ("grasp", self._hold(CLOSE, 8), 10),
            ("up", self._goto(lambda: np.r_[can()[:2], carry_z], CLOSE, tol=0.02), 60),
            ("carry", self._goto(lambda: np.r_[goal[:2], carry_z], CLOSE, tol=0.015), 100),
            ("lower", self._goto(lambda: np.r_[goal[:2], goal[2] + 0.12], CLOSE, tol=0.015, max_speed=0.6), 60),
            ("release", self._hold(OPEN, 10), 12),
            ("retreat", self._goto(lambda: np.r_[goal[:2], carry_z], OPEN, tol=0.02), 60),
        ]


class SquareExpert(_RobosuiteWaypointExpert):
    """Grasp the square nut by its handle and drop it over the square peg (peg1)."""

    yaw_offset = np.pi / 2  # gripper yaw relative to the handle axis

    def _plan(self):
        rs = self.rs
        nut = rs.nuts[0]
        handle_sid = rs.sim.model.site_name2id(nut.important_sites["handle"])
        nut_body = rs.obj_body_id[nut.name]
        handle = lambda: np.array(rs.sim.data.site_xpos[handle_sid])  # noqa: E731
        center = lambda: self.body_pos(nut_body)  # noqa: E731
        peg = self.body_pos("peg1")
        home_yaw = self.home_rot.as_euler("xyz")[2]
        state = {"i": np.zeros(2)}

        def grasp_rot():
            axis = handle() - center()
            yaw = np.arctan2(axis[1], axis[0]) + self.yaw_offset
            delta = _wrap_half_turn(yaw - home_yaw)
            return _yaw_rotation(delta) * self.home_rot

        carry_z = peg[2] + 0.20
        table_z = float(rs.table_offset[2])
        peg_yaw = self.body_rot("peg1").as_euler("xyz")[2]
        integ = {"xy": np.zeros(2)}

        def nut_yaw_error() -> float:
            # the square hole matches the square peg every quarter turn
            yaw = self.body_rot(nut_body).as_euler("xyz")[2]
            return (yaw - peg_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4

        def carry_rot():
            # closed loop on the nut's yaw: turn the hand by the nut's yaw error
            return _yaw_rotation(-nut_yaw_error()) * self.eef_rot()

        def xy_error():
            return peg[:2] - center()[:2]

        def carry(z_fn, tol_xy, use_integral, done_extra=lambda: True):
            def fn():
                err = xy_error()
                if use_integral:
                    integ["xy"] = np.clip(integ["xy"] + 0.3 * err, -0.02, 0.02)
                target = np.r_[self.eef_pos()[:2] + err + (integ["xy"] if use_integral else 0.0), z_fn()]
                self._last_gripper = CLOSE
                done = np.linalg.norm(err) < tol_xy and abs(nut_yaw_error()) < 0.03 and done_extra()
                return self._pose_action(target, carry_rot(), CLOSE), done

            return fn

        def lower_z():
            # bring the nut (not the hand) down to just above the table
            return self.eef_pos()[2] + (table_z + 0.01 - center()[2])

        return [
            ("settle", self._hold(OPEN, 10), 10),
            ("above", self._goto(lambda: handle() + [0, 0, 0.08], OPEN, tol=0.01, rot_fn=grasp_rot, rot_tol=0.05), 80),
            ("descend", self._goto(lambda: handle() + [0, 0, -0.005], OPEN, tol=0.006, rot_fn=grasp_rot, max_speed=0.5), 40),
            ("grasp", self._hold(CLOSE, 10, rot_fn=grasp_rot), 12),
            ("up", self._goto(lambda: np.r_[self.eef_pos()[:2], carry_z], CLOSE, tol=0.03), 60),
            ("move", carry(lambda: carry_z, 0.01, False), 80),
            ("align", carry(lambda: carry_z, 0.003, True), 60),
            ("lower", carry(lower_z, 0.004, True, lambda: center()[2] < table_z + 0.03), 80),
            ("release", self._hold(OPEN, 8, rot_fn=lambda: self.eef_rot()), 10),
            ("retreat", self._goto(lambda: np.r_[self.eef_pos()[:2], carry_z], OPEN, tol=0.02, rot_fn=lambda: self.eef_rot()), 60),
        ]


class ToolHangExpert(_RobosuiteWaypointExpert):
    """Honest attempt: insert the frame into the stand, then hang the tool on it.

    Both stages are open-loop waypoints on privileged poses; see docs/envs.md for
    its measured success rate.
    """

    def _plan(self):
        rs = self.rs
        frame_body = rs.sim.model.body_id2name(rs.obj_body_id["frame"])
        tool_body = rs.sim.model.body_id2name(rs.obj_body_id["tool"])
        stand_body = rs.sim.model.body_id2name(rs.obj_body_id["stand"])
        frame = lambda: self.body_pos(frame_body)  # noqa: E731
        tool = lambda: self.body_pos(tool_body)  # noqa: E731
        stand = self.body_pos(stand_body)
        home_yaw = self.home_rot.as_euler("xyz")[2]

        def yaw_of(body, offset):
            def rot():
                r = self.body_rot(body)
                x = r.apply([1.0, 0.0, 0.0])
                yaw = np.arctan2(x[1], x[0]) + offset
                return _yaw_rotation(_wrap_half_turn(yaw - home_yaw)) * self.home_rot

            return rot

        held = {}

        def keep_rot():
            if "r" not in held or self.phase_t == 0 and "fresh" in held:
                held["r"] = self.eef_rot()
            return held["r"]

        frame_rot = yaw_of(frame_body, np.pi / 2)
        tool_rot = yaw_of(tool_body, np.pi / 2)
        top = stand + [0, 0, 0.45]
        return [
            ("frame_above", self._goto(lambda: frame() + [0, 0, 0.08], OPEN, tol=0.01, rot_fn=frame_rot, rot_tol=0.05), 80),
            ("frame_down", self._goto(lambda: frame() + [0, 0, 0.0], OPEN, tol=0.006, rot_fn=frame_rot, max_speed=0.5), 40),
            ("frame_grasp", self._hold(CLOSE, 10, rot_fn=frame_rot), 12),
            ("frame_up", self._goto(lambda: np.r_[self.eef_pos()[:2], top[2]], CLOSE, tol=0.02, rot_fn=keep_rot), 80),
            ("frame_over", self._goto(lambda: np.r_[top[:2], top[2]], CLOSE, tol=0.01, rot_fn=keep_rot), 100),
            ("frame_insert", self._goto(lambda: np.r_[top[:2], top[2] - 0.1], CLOSE, tol=0.01, rot_fn=keep_rot, max_speed=0.3), 80),
            ("frame_release", self._hold(OPEN, 10, rot_fn=keep_rot), 12),
            ("tool_above", self._goto(lambda: tool() + [0, 0, 0.10], OPEN, tol=0.01, rot_fn=tool_rot, rot_tol=0.05), 100),
            ("tool_down", self._goto(lambda: tool() + [0, 0, 0.0], OPEN, tol=0.006, rot_fn=tool_rot, max_speed=0.5), 40),
            ("tool_grasp", self._hold(CLOSE, 10, rot_fn=tool_rot), 12),
            ("tool_up", self._goto(lambda: np.r_[self.eef_pos()[:2], top[2] + 0.1], CLOSE, tol=0.02, rot_fn=keep_rot), 80),
            ("tool_over", self._goto(lambda: np.r_[frame()[:2], top[2] + 0.1], CLOSE, tol=0.01, rot_fn=keep_rot), 100),
            ("tool_hang", self._goto(lambda: np.r_[frame()[:2], top[2]], CLOSE, tol=0.01, rot_fn=keep_rot, max_speed=0.3), 80),
            ("tool_release", self._hold(OPEN, 10, rot_fn=keep_rot), 12),
        ]


# ---------------------------------------------------------------------------
# ManiSkill motion-planning experts (plan on a twin, replay)
# ---------------------------------------------------------------------------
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
            from .maniskill_env import _patch_table_scene_init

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


_ROBOSUITE_EXPERTS = {
    "Lift": LiftExpert,
    "PickPlaceCan": CanExpert,
    "NutAssemblySquare": SquareExpert,
    "ToolHang": ToolHangExpert,
}


def make_expert(task: str, env) -> Expert:
    """Scripted expert for ``task`` acting in ``env`` (an env from :func:`make_env`)."""
    from . import TASKS

    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
    spec = TASKS[task]
    if spec.simulator == "robosuite":
        return _ROBOSUITE_EXPERTS[spec.sim_id](env)
    return ManiSkillMotionPlanningExpert(env)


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
