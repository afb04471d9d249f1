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


def _wrap_pi(angle: float) -> float:
    """Angle into [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) between two vectors."""
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _horizontal(v: np.ndarray) -> np.ndarray:
    h = np.array([v[0], v[1], 0.0])
    return h / (np.linalg.norm(h) + 1e-12)


def _frame_of(x_axis: np.ndarray, z_axis: np.ndarray) -> Rotation:
    """Rotation whose x axis is ``x_axis`` and whose z axis is (made) orthogonal ``z_axis``."""
    x = x_axis / np.linalg.norm(x_axis)
    z = z_axis - np.dot(z_axis, x) * x
    z = z / np.linalg.norm(z)
    return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))


class ToolHangExpert(_RobosuiteWaypointExpert):
    """Tool Hang as a phase machine with closed-loop servoing on privileged poses.

    Stage 1, the frame (an inverted L lying flat on its grip): grasp the grip from
    above with the fingers across the post, lift, turn it about the vertical until its
    bar points the way we want it, then pitch it 90 degrees about the bar axis so the
    post hangs vertical with the tip down; servo the tip over the stand's tube, align
    (PI loop on the tip, orientation servo on the frame) and lower it in; release and
    back off. Stage 2, the tool (a wrench lying flat on its grip): grasp the grip from
    above, turn it about the vertical so its handle lies along the frame's bar, pitch it
    so the handle hangs down and the big hole's axis runs along the bar, servo the hole
    centre onto the bar line just outside the hook, thread it past the hook, release
    and back off so the tool hangs on its own.

    While holding an object every phase servos the *object* (a point on it and its
    orientation, read from the simulator each step), not the hand, so slip in the
    grasp is corrected. ``milestones`` says which stages an episode reached (see
    :attr:`MILESTONES`); ``phase_log`` lists ``(phase, step)`` as phases were entered.
    """

    MILESTONES = ("frame_grasped", "frame_upright", "frame_inserted", "tool_grasped", "tool_hung")

    # Direction (world yaw) of the frame's x axis (from the hook end toward the post,
    # i.e. the way the tool is pushed onto the bar) once the frame stands in the stand.
    bar_yaw = np.pi
    frame_grasp_sign = 1.0  # eef x = sign * frame x at the grasp (picks one of the two hand yaws)
    tool_grasp_sign = -1.0  # eef x = sign * tool y at the grasp
    handle_side = 1.0  # tool handle (hole -> grip) along handle_side * (up x bar direction)
    hook_lift = 0.006  # hole centre this far above the bar line while threading past the hook
    thread_depth = 0.035  # how far past the bar's end the hole centre goes

    # ------------------------------------------------------------------ set-up
    def reset(self, td):
        rs = self.rs
        m = self.sim.model
        self.t = 0
        self.home_rot = self.eef_rot()
        self.milestones = dict.fromkeys(self.MILESTONES, False)
        self.phase_log: list[tuple[str, int]] = []
        self._frame_b = rs.obj_body_id["frame"]
        self._tool_b = rs.obj_body_id["tool"]
        self._site = dict(rs.obj_site_id)
        self._grip_g = m.geom_name2id("frame_grip_frame")
        self._tool_grip_g = m.geom_name2id("tool_grip_g0")
        self._base_g = rs.obj_geom_id["stand_base"]
        self._wall_g = [rs.obj_geom_id[f"stand_wall_{i}"] for i in range(4)]
        self._wall_half_h = float(m.geom_size[self._wall_g[0]][2])
        self.table_z = float(rs.table_offset[2])
        self._integ = np.zeros(3)
        self._enter("settle")

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self.phase_t = 0
        self._integ = np.zeros(3)
        self._mem = {}
        self.phase_log.append((phase, self.t))

    # ------------------------------------------------------------ privileged reads
    def site(self, name) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self._site[name]])

    def geom_pos(self, gid) -> np.ndarray:
        return np.array(self.sim.data.geom_xpos[gid])

    def frame_rot(self) -> Rotation:
        return self.body_rot(self._frame_b)

    def tool_rot(self) -> Rotation:
        return self.body_rot(self._tool_b)

    def grasping(self, obj) -> bool:
        return bool(self.rs._check_grasp(gripper=self.rs.robots[0].gripper, object_geoms=obj))

    def frame_tilt(self) -> float:
        """Angle (rad) between the frame's post (its z axis) and the vertical."""
        return _angle(self.frame_rot().as_matrix()[:, 2], np.array([0.0, 0.0, 1.0]))

    def tube_top(self) -> np.ndarray:
        """Centre of the mouth of the stand's square tube (mean of its four walls)."""
        walls = [self.geom_pos(g) for g in self._wall_g]
        centre = np.mean(walls, axis=0)
        return np.r_[centre[:2], centre[2] + self._wall_half_h]

    def base_top_z(self) -> float:
        return float(self.geom_pos(self._base_g)[2] + 0.005)

    def bar(self):
        """(hook end, unit vector from the hook end toward the post, frame's up axis)."""
        hang = self.site("frame_hang_site")
        corner = self.site("frame_intersection_site")
        u = (corner - hang) / np.linalg.norm(corner - hang)
        up = self.frame_rot().as_matrix()[:, 2]
        up = up - np.dot(up, u) * u
        return hang, u, up / np.linalg.norm(up)

    def hole(self) -> np.ndarray:
        return self.site("tool_hole1_center")

    # ------------------------------------------------------------------ control
    def _servo(self, point, target, gripper, obj_rot=None, obj_target=None, hand_target=None,
               max_speed=1.0, max_rot=1.0, ki=0.0, i_lim=0.01):
        """Action that moves ``point`` (on the hand or a held object) to ``target`` and
        turns the held object from ``obj_rot`` to ``obj_target`` (or the hand to
        ``hand_target``). ``ki`` > 0 adds an integral term on the position error."""
        a = np.zeros(7, dtype=np.float32)
        err = np.asarray(target, dtype=np.float64) - np.asarray(point, dtype=np.float64)
        if ki > 0:
            self._integ = np.clip(self._integ + ki * err, -i_lim, i_lim)
            err = err + self._integ
        a[:3] = _clip_norm(err / POS_SCALE, max_speed)
        if obj_target is not None:
            rv = (obj_target * obj_rot.inv()).as_rotvec()
        elif hand_target is not None:
            rv = (hand_target * self.eef_rot().inv()).as_rotvec()
        else:
            rv = np.zeros(3)
        a[3:6] = _clip_norm(rv / ROT_SCALE, max_rot)
        a[6] = gripper
        return a

    @staticmethod
    def _rot_err(a: Rotation, b: Rotation) -> float:
        return float(np.linalg.norm((a * b.inv()).as_rotvec()))

    def _down_grasp_rot(self, finger_axis: np.ndarray) -> Rotation:
        """Hand pointing straight down with its fingers closing along ``finger_axis``."""
        x = _horizontal(finger_axis)
        z = np.array([0.0, 0.0, -1.0])
        return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))

    def _update_milestones(self) -> None:
        ms = self.milestones
        rs = self.rs
        if not ms["frame_grasped"] and self.grasping(rs.frame) and self.geom_pos(self._grip_g)[2] > self.table_z + 0.04:
            ms["frame_grasped"] = True
        if ms["frame_grasped"] and not ms["frame_upright"] and self.frame_tilt() < np.deg2rad(10) and self.grasping(rs.frame):
            ms["frame_upright"] = True
        if not ms["frame_inserted"] and rs._check_frame_assembled():
            ms["frame_inserted"] = True
        if not ms["tool_grasped"] and self.grasping(rs.tool) and self.geom_pos(self._tool_grip_g)[2] > self.table_z + 0.04:
            ms["tool_grasped"] = True
        if not ms["tool_hung"] and rs._check_tool_on_frame():
            ms["tool_hung"] = True

    def act(self, td) -> torch.Tensor:
        self._update_milestones()
        for _ in range(8):  # a phase may hand over to the next one at once
            out = getattr(self, "_p_" + self.phase)()
            if isinstance(out, str):
                self._enter(out)
                continue
            break
        else:  # pragma: no cover - phase machine bug
            raise RuntimeError(f"tool_hang expert: phase loop at {self.phase!r}")
        self.phase_t += 1
        self.t += 1
        return torch.as_tensor(out, dtype=torch.float32)

    def _hold_here(self, gripper, rot=None):
        if "hold" not in self._mem:
            self._mem["hold"] = (self.eef_pos(), rot if rot is not None else self.eef_rot())
        pos, r = self._mem["hold"]
        return self._servo(self.eef_pos(), pos, gripper, hand_target=r)

    # ------------------------------------------------------------ stage 1: frame
    def _frame_grasp_rot(self) -> Rotation:
        x_f = self.frame_rot().as_matrix()[:, 0]
        return self._down_grasp_rot(self.frame_grasp_sign * x_f)

    def _frame_target_rot(self) -> Rotation:
        """Frame standing: post (z) vertical, bar (x) along ``bar_yaw``."""
        x = np.array([np.cos(self.bar_yaw), np.sin(self.bar_yaw), 0.0])
        return _frame_of(x, np.array([0.0, 0.0, 1.0]))

    def _p_settle(self):
        if self.phase_t >= 8:
            return "frame_above"
        return self._hold_here(OPEN, self.home_rot)

    def _p_frame_above(self):
        grip = self.geom_pos(self._grip_g)
        target = grip + [0, 0, 0.07]
        rot = self._frame_grasp_rot()
        if (np.linalg.norm(target - self.eef_pos()) < 0.01 and self._rot_err(rot, self.eef_rot()) < 0.05) or self.phase_t > 80:
            return "frame_down"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=rot)

    def _p_frame_down(self):
        grip = self.geom_pos(self._grip_g)
        target = grip + [0, 0, 0.002]
        if np.linalg.norm(target - self.eef_pos()) < 0.004 or self.phase_t > 40:
            return "frame_close"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=self._frame_grasp_rot(), max_speed=0.6)

    def _p_frame_close(self):
        if self.phase_t >= 8:
            return "frame_lift"
        return self._hold_here(CLOSE, self._frame_grasp_rot())

    def _p_frame_lift(self):
        target = np.r_[self.eef_pos()[:2], 1.0]
        if self.eef_pos()[2] > 0.95:
            if not self.grasping(self.rs.frame):
                return "frame_regrasp"
            return "frame_yaw"
        return self._servo(self.eef_pos(), target, CLOSE, hand_target=self._mem.setdefault("r", self.eef_rot()))

    def _p_frame_regrasp(self):
        # missed: open, go back up, try again
        if self.phase_t >= 10:
            return "frame_above"
        return self._servo(self.eef_pos(), np.r_[self.eef_pos()[:2], 1.0], OPEN, hand_target=self.eef_rot())

    def _turn_point(self):
        return np.array([-0.08, -0.12, 1.12])

    def _p_frame_yaw(self):
        # turn about the vertical so the bar points along bar_yaw (frame still flat)
        r = self.frame_rot()
        x_f = r.as_matrix()[:, 0]
        dyaw = _wrap_pi(self.bar_yaw - np.arctan2(x_f[1], x_f[0]))
        target = _yaw_rotation(dyaw) * r
        grip = self.geom_pos(self._grip_g)
        if abs(dyaw) < 0.05 or self.phase_t > 80:
            return "frame_pitch"
        return self._servo(grip, self._turn_point(), CLOSE, obj_rot=r, obj_target=target)

    def _p_frame_pitch(self):
        r = self.frame_rot()
        target = self._frame_target_rot()
        grip = self.geom_pos(self._grip_g)
        if self._rot_err(target, r) < 0.04 or self.phase_t > 80:
            return "frame_carry"
        return self._servo(grip, self._turn_point(), CLOSE, obj_rot=r, obj_target=target)

    def _p_frame_carry(self):
        tip = self.site("frame_tip_site")
        target = self.tube_top() + [0, 0, 0.03]
        r = self.frame_rot()
        if np.linalg.norm(target - tip) < 0.006 or self.phase_t > 80:
            return "frame_align"
        return self._servo(tip, target, CLOSE, obj_rot=r, obj_target=self._frame_target_rot())

    def _p_frame_align(self):
        tip = self.site("frame_tip_site")
        target = self.tube_top() + [0, 0, 0.02]
        r = self.frame_rot()
        xy = np.linalg.norm((target - tip)[:2])
        ok = xy < 0.0008 and self.frame_tilt() < np.deg2rad(0.6)
        self._mem["ok"] = self._mem.get("ok", 0) + 1 if ok else 0
        if self._mem["ok"] >= 3 or self.phase_t > 60:
            return "frame_insert"
        return self._servo(tip, target, CLOSE, obj_rot=r, obj_target=self._frame_target_rot(), ki=0.2)

    def _p_frame_insert(self):
        tip = self.site("frame_tip_site")
        top = self.tube_top()
        goal_z = self.base_top_z() + 0.002
        # the target runs ahead of the tip by at most 1 cm: slow, servoed descent
        z = max(goal_z, tip[2] - 0.01)
        target = np.r_[top[:2], z]
        r = self.frame_rot()
        hist = self._mem.setdefault("z", [])
        hist.append(tip[2])
        stalled = len(hist) > 8 and hist[-8] - hist[-1] < 0.001
        if (tip[2] < goal_z + 0.01) or (stalled and self.rs._check_frame_assembled()) or self.phase_t > 80:
            return "frame_release"
        return self._servo(tip, target, CLOSE, obj_rot=r, obj_target=self._frame_target_rot(), ki=0.2)

    def _p_frame_release(self):
        if self.phase_t >= 6:
            return "frame_retreat"
        return self._hold_here(OPEN)

    def _p_frame_retreat(self):
        # back the open hand out of the frame along its own axis, then up
        if "goal" not in self._mem:
            back = -self.eef_rot().as_matrix()[:, 2]  # against the approach direction
            self._mem["goal"] = self.eef_pos() + 0.07 * _horizontal(back)
            self._mem["r"] = self.eef_rot()
        goal = self._mem["goal"]
        if np.linalg.norm(goal - self.eef_pos()) < 0.015 or self.phase_t > 30:
            return "frame_clear"
        return self._servo(self.eef_pos(), goal, OPEN, hand_target=self._mem["r"], max_speed=0.6)

    def _p_frame_clear(self):
        if "goal" not in self._mem:
            self._mem["goal"] = self.eef_pos() + [0, 0, 0.08]
            self._mem["r"] = self.eef_rot()
        goal = self._mem["goal"]
        if np.linalg.norm(goal - self.eef_pos()) < 0.02 or self.phase_t > 30:
            return "tool_prep"
        return self._servo(self.eef_pos(), goal, OPEN, hand_target=self._mem["r"])

    # ------------------------------------------------------------- stage 2: tool
    def _tool_grasp_rot(self) -> Rotation:
        y_t = self.tool_rot().as_matrix()[:, 1]
        return self._down_grasp_rot(self.tool_grasp_sign * y_t)

    def _tool_handle_dir(self) -> np.ndarray:
        _, u, up = self.bar()
        d = self.handle_side * np.cross(up, u)
        return d / np.linalg.norm(d)

    def _tool_target_rot(self) -> Rotation:
        """Tool ready to thread: hole axis (z) along the bar (toward the post), handle (x)
        level and sideways, so the hand (pointing away from the post) passes beside it."""
        _, u, _ = self.bar()
        return _frame_of(self._tool_handle_dir(), u)

    def _p_tool_prep(self):
        # high over the tool, turn the hand to point down before coming close
        grip = self.geom_pos(self._tool_grip_g)
        target = np.r_[grip[:2], max(self.eef_pos()[2], 1.08)]
        rot = self._tool_grasp_rot()
        if self._rot_err(rot, self.eef_rot()) < 0.15 or self.phase_t > 80:
            return "tool_above"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=rot, max_speed=0.5)

    def _p_tool_above(self):
        grip = self.geom_pos(self._tool_grip_g)
        target = grip + [0, 0, 0.07]
        rot = self._tool_grasp_rot()
        if (np.linalg.norm(target - self.eef_pos()) < 0.01 and self._rot_err(rot, self.eef_rot()) < 0.05) or self.phase_t > 100:
            return "tool_down"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=rot)

    def _p_tool_down(self):
        grip = self.geom_pos(self._tool_grip_g)
        target = grip + [0, 0, 0.002]
        if np.linalg.norm(target - self.eef_pos()) < 0.004 or self.phase_t > 40:
            return "tool_close"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=self._tool_grasp_rot(), max_speed=0.6)

    def _p_tool_close(self):
        if self.phase_t >= 8:
            return "tool_lift"
        return self._hold_here(CLOSE, self._tool_grasp_rot())

    def _p_tool_lift(self):
        target = np.r_[self.eef_pos()[:2], 1.05]
        if self.eef_pos()[2] > 0.95:
            if not self.grasping(self.rs.tool):
                return "tool_regrasp"
            return "tool_yaw"
        return self._servo(self.eef_pos(), target, CLOSE, hand_target=self._mem.setdefault("r", self.eef_rot()))

    def _p_tool_regrasp(self):
        if self.phase_t >= 10:
            return "tool_above"
        return self._servo(self.eef_pos(), np.r_[self.eef_pos()[:2], 1.05], OPEN, hand_target=self.eef_rot())

    def _tool_stage_point(self):
        hang, u, up = self.bar()
        # hole centre well outside the hook end, a little above the bar
        return hang - 0.05 * u + 0.03 * up

    def _p_tool_yaw(self):
        # turn about the vertical so the handle (x) points the way it will when threading
        r = self.tool_rot()
        x_t = r.as_matrix()[:, 0]
        want = _horizontal(self._tool_handle_dir())
        dyaw = _wrap_pi(np.arctan2(want[1], want[0]) - np.arctan2(x_t[1], x_t[0]))
        target = _yaw_rotation(dyaw) * r
        if abs(dyaw) < 0.05 or self.phase_t > 80:
            return "tool_pitch"
        grip = self.geom_pos(self._tool_grip_g)
        return self._servo(grip, np.r_[grip[:2], 1.05], CLOSE, obj_rot=r, obj_target=target)

    def _p_tool_pitch(self):
        r = self.tool_rot()
        target = self._tool_target_rot()
        if self._rot_err(target, r) < 0.04 or self.phase_t > 80:
            return "tool_carry"
        grip = self.geom_pos(self._tool_grip_g)
        return self._servo(grip, np.r_[grip[:2], 1.05], CLOSE, obj_rot=r, obj_target=target)

    def _p_tool_carry(self):
        target = self._tool_stage_point()
        hole = self.hole()
        if np.linalg.norm(target - hole) < 0.006 or self.phase_t > 80:
            return "tool_align"
        return self._servo(hole, target, CLOSE, obj_rot=self.tool_rot(), obj_target=self._tool_target_rot())

    def _p_tool_align(self):
        hang, u, up = self.bar()
        target = hang - 0.02 * u + self.hook_lift * up
        hole = self.hole()
        err = np.linalg.norm(target - hole)
        rerr = self._rot_err(self._tool_target_rot(), self.tool_rot())
        ok = err < 0.001 and rerr < 0.02
        self._mem["ok"] = self._mem.get("ok", 0) + 1 if ok else 0
        if self._mem["ok"] >= 3 or self.phase_t > 60:
            return "tool_thread"
        return self._servo(hole, target, CLOSE, obj_rot=self.tool_rot(), obj_target=self._tool_target_rot(), ki=0.2)

    def _p_tool_thread(self):
        hang, u, up = self.bar()
        hole = self.hole()
        depth = float(np.dot(hole - hang, u))
        goal = min(self.thread_depth, depth + 0.008)
        target = hang + goal * u + self.hook_lift * up
        if depth > self.thread_depth - 0.003 or self.phase_t > 80:
            return "tool_release"
        return self._servo(hole, target, CLOSE, obj_rot=self.tool_rot(), obj_target=self._tool_target_rot(), ki=0.2)

    def _p_tool_release(self):
        if self.phase_t >= 8:
            return "tool_retreat"
        return self._hold_here(OPEN)

    def _p_tool_retreat(self):
        if "goal" not in self._mem:
            back = -self.eef_rot().as_matrix()[:, 2]
            self._mem["goal"] = self.eef_pos() + 0.10 * back
            self._mem["r"] = self.eef_rot()
        goal = self._mem["goal"]
        if np.linalg.norm(goal - self.eef_pos()) < 0.01 or self.phase_t > 60:
            return "done"
        return self._servo(self.eef_pos(), goal, OPEN, hand_target=self._mem["r"])

    def _p_done(self):
        return self._hold_here(OPEN)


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
