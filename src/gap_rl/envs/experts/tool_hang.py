"""The Tool Hang expert: a phase machine servoing the held object on privileged poses,
with joint-space moves for the large turns (see :class:`ToolHangExpert`)."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from gap_rl.envs.experts.base import CLOSE, OPEN, POS_SCALE, ROT_SCALE
from gap_rl.envs.experts.robosuite_waypoints import _RobosuiteWaypointExpert
from gap_rl.envs.stages import grasping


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


class _ArmKinematics:
    """Forward / inverse kinematics of the robot arm on a private ``MjData``.

    The experts act through OSC_POSE deltas, which move the hand along the shortest
    rotation and let the 7-DOF arm drift into its joint limits on large turns. For
    those moves we pick a joint-space goal here (damped least squares, null space
    pushed away from the limits and toward the start posture), interpolate in joint
    space and command the hand pose of the interpolated configuration.
    """

    def __init__(self, rs):
        import mujoco

        self._mj = mujoco
        self.model = rs.sim.model._model
        self.src = rs.sim.data._data
        self.data = mujoco.MjData(self.model)
        robot = rs.robots[0]
        self.qadr = np.array(robot._ref_joint_pos_indexes)
        jids = [rs.sim.model.joint_name2id(j) for j in robot.robot_joints]
        self.lo = np.array(self.model.jnt_range[jids, 0])
        self.hi = np.array(self.model.jnt_range[jids, 1])
        self.site = robot.eef_site_id["right"]
        self._jp = np.zeros((3, self.model.nv))
        self._jr = np.zeros((3, self.model.nv))
        self._dadr = np.array(robot._ref_joint_vel_indexes)

    def q(self) -> np.ndarray:
        return np.array(self.src.qpos[self.qadr])

    def fk(self, q) -> tuple[np.ndarray, Rotation]:
        d = self.data
        d.qpos[:] = self.src.qpos
        d.qpos[self.qadr] = q
        self._mj.mj_kinematics(self.model, d)
        return np.array(d.site_xpos[self.site]), Rotation.from_matrix(np.array(d.site_xmat[self.site]).reshape(3, 3))

    def margin(self, q) -> float:
        return float(np.min(np.minimum(q - self.lo, self.hi - q)))

    def ik(self, pos, rot: Rotation, q0, iters: int = 300) -> tuple[np.ndarray, float]:
        """Joint configuration reaching (pos, rot) near ``q0``; returns (q, pose error)."""
        q = np.clip(np.array(q0, dtype=np.float64), self.lo + 1e-3, self.hi - 1e-3)
        span = self.hi - self.lo
        err = np.inf
        for _ in range(iters):
            p, r = self.fk(q)
            e = np.r_[np.asarray(pos) - p, (rot * r.inv()).as_rotvec()]
            err = float(np.linalg.norm(e))
            if err < 1e-5:
                break
            self._mj.mj_comPos(self.model, self.data)
            self._mj.mj_jacSite(self.model, self.data, self._jp, self._jr, self.site)
            jac = np.r_[self._jp[:, self._dadr], self._jr[:, self._dadr]]
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-4 * np.eye(6))
            # null space: away from the joint limits, then toward the start posture
            x = (q - self.lo) / span
            away = (1.0 / (x + 0.02) ** 2 - 1.0 / (1.02 - x) ** 2) / span
            null = 0.002 * away + 0.05 * (q0 - q)
            dq = pinv @ e + (np.eye(len(q)) - pinv @ jac) @ null
            dq = _clip_norm(dq, 0.2)
            q = np.clip(q + dq, self.lo + 1e-3, self.hi - 1e-3)
        return q, err


class ToolHangExpert(_RobosuiteWaypointExpert):
    """Tool Hang as a phase machine with closed-loop servoing on privileged poses.

    Stage 1, the frame (an inverted L lying flat on its grip): grasp the grip with the
    fingers across the post, the approach tilted from the frame's normal toward its
    tip (so the hand ends up pointing down-and-back, a comfortable arm posture, once
    the frame stands); lift; turn it upright (a joint-space move, see
    :class:`_ArmKinematics`) with its bar along +y, square to the stand's square tube,
    and the tip above the tube; servo the tip over the tube (PI loop on the tip,
    orientation servo on the frame), lower it in, release and back off. Stage 2, the
    tool (a wrench lying flat on its grip): grasp the grip from above, lift, turn it
    (joint-space move) so its handle hangs from the big hole and the hole faces the
    bar's hook end; thread the hole over the hook along :attr:`thread_path` (tilted,
    see there), release and back off so the tool hangs on its own.

    While an object is held, the servo phases servo the *object* (a point on it and its
    orientation, read from the simulator every step), so slip in the grasp is
    corrected; a missed grasp is retried, a jammed threading backs out and retries.
    ``phase_log`` lists ``(phase, step)`` as phases were entered; which of the task's
    stages an episode reached is the env's to say (``env.stages_reached``, see
    :mod:`gap_rl.envs.stages`).
    """

    bar_yaw = np.pi / 2  # world yaw of the frame's x axis (hook end -> post) once it stands
    frame_grasp_tilt = 0.6  # rad: grasp approach tilted from the frame's normal toward its tip
    joint_speed = 0.06  # rad per step for joint-space moves

    # ------------------------------------------------------------------ set-up
    def reset(self, td):
        rs = self.rs
        m = self.sim.model
        self.t = 0
        self.kin = _ArmKinematics(rs)
        self.home_rot = self.eef_rot()
        self.phase_log: list[tuple[str, int]] = []
        self._frame_b = rs.obj_body_id["frame"]
        self._tool_b = rs.obj_body_id["tool"]
        self._site = dict(rs.obj_site_id)
        self._grip_g = m.geom_name2id("frame_grip_frame")
        self._tool_grip_g = m.geom_name2id("tool_grip_g0")
        self._base_g = rs.obj_geom_id["stand_base"]
        self._wall_g = [rs.obj_geom_id[f"stand_wall_{i}"] for i in range(4)]
        self._wall_half_h = float(m.geom_size[self._wall_g[0]][2])
        self._integ = np.zeros(3)
        self._last_gripper = OPEN
        self._thread_tries = 0
        self._path_k = 1
        self._ref = None  # threading reference (tilt, along, up), shared by its phases
        self.phase = None
        self._enter("settle")

    def _enter(self, phase: str) -> None:
        if not (phase.startswith("tool_") and self.phase in ("tool_align", "tool_thread", "tool_unjam")):
            self._integ = np.zeros(3)  # the threading phases share their integral term
        self.phase = phase
        self.phase_t = 0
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
        return grasping(self.rs, obj)

    def frame_tilt(self) -> float:
        """Angle (rad) between the frame's post (its z axis) and the vertical."""
        return _angle(self.frame_rot().as_matrix()[:, 2], np.array([0.0, 0.0, 1.0]))

    def tube_top(self) -> np.ndarray:
        """Centre of the mouth of the stand's square tube (mean of its four walls)."""
        centre = np.mean([self.geom_pos(g) for g in self._wall_g], axis=0)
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
        """Action moving ``point`` (on the hand or a held object) to ``target`` and turning
        the held object from ``obj_rot`` to ``obj_target`` (or the hand to ``hand_target``).
        For a held object the hand is sent to the pose that puts ``point`` at ``target``
        once the turn is done, so turning and moving do not fight each other (the point
        may be far from the hand). ``ki`` > 0 adds an integral term on the position error."""
        a = np.zeros(7, dtype=np.float32)
        point = np.asarray(point, dtype=np.float64)
        err = np.asarray(target, dtype=np.float64) - point
        if ki > 0:
            self._integ = np.clip(self._integ + ki * err, -i_lim, i_lim)
            err = err + self._integ
        if obj_target is not None:
            rel = obj_target * obj_rot.inv()
            hand = self.eef_pos()
            err = point + err + rel.apply(hand - point) - hand
        a[:3] = _clip_norm(err / POS_SCALE, max_speed)
        if obj_target is not None:
            rv = rel.as_rotvec()
        elif hand_target is not None:
            rv = (hand_target * self.eef_rot().inv()).as_rotvec()
        else:
            rv = np.zeros(3)
        a[3:6] = _clip_norm(rv / ROT_SCALE, max_rot)
        a[6] = gripper
        self._last_gripper = gripper
        return a

    @staticmethod
    def _rot_err(a: Rotation, b: Rotation) -> float:
        return float(np.linalg.norm((a * b.inv()).as_rotvec()))

    def _hand_for(self, obj_pos, obj_rot: Rotation, goal_pos, goal_rot: Rotation):
        """Hand pose that puts a held object (now at obj_pos/obj_rot) at goal_pos/goal_rot."""
        rel = goal_rot * obj_rot.inv()
        return goal_pos + rel.apply(self.eef_pos() - obj_pos), rel * self.eef_rot()

    def _joint_move(self, goal_fn, gripper, tol=0.01, rot_tol=0.05):
        """Phase body: joint-space move to the IK solution of the hand pose ``goal_fn()``
        (computed once, at the start of the phase). Returns (action, done)."""
        mem = self._mem
        if "q_goal" not in mem:
            pos, rot = goal_fn()
            q0 = self.kin.q()
            q_goal, _ = self.kin.ik(pos, rot, q0)
            mem.update(q_goal=q_goal, q_ref=q0)
        d = mem["q_goal"] - mem["q_ref"]
        n = float(np.max(np.abs(d))) / self.joint_speed
        mem["q_ref"] = mem["q_ref"] + (d / n if n > 1 else d)
        ref_pos, ref_rot = self.kin.fk(mem["q_ref"])
        done = (n <= 1 and np.linalg.norm(ref_pos - self.eef_pos()) < tol
                and self._rot_err(ref_rot, self.eef_rot()) < rot_tol)
        return self._servo(self.eef_pos(), ref_pos, gripper, hand_target=ref_rot), done

    def _down_grasp_rot(self, finger_axis: np.ndarray) -> Rotation:
        """Hand pointing straight down with its fingers closing along ``finger_axis``."""
        x = _horizontal(finger_axis)
        z = np.array([0.0, 0.0, -1.0])
        return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))

    def act(self, td) -> torch.Tensor:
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

    def _back_off(self, dist, nxt, budget=30):
        """Open hand backs out along its own axis by ``dist``."""
        if "goal" not in self._mem:
            self._mem["goal"] = self.eef_pos() - dist * self.eef_rot().as_matrix()[:, 2]
            self._mem["r"] = self.eef_rot()
        goal = self._mem["goal"]
        if np.linalg.norm(goal - self.eef_pos()) < 0.01 or self.phase_t > budget:
            return nxt
        return self._servo(self.eef_pos(), goal, OPEN, hand_target=self._mem["r"], max_speed=0.6)

    # ------------------------------------------------------------ stage 1: frame
    def _frame_grasp_local(self) -> Rotation:
        """Hand orientation in the frame's coordinates at the grasp: fingers across the
        grip (frame x), approach along the frame's normal (y) tilted toward the tip (-z)."""
        t = self.frame_grasp_tilt
        x = np.array([1.0, 0.0, 0.0])
        z = np.array([0.0, np.cos(t), -np.sin(t)])
        return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))

    def _frame_grasp_rot(self) -> Rotation:
        return self.frame_rot() * self._frame_grasp_local()

    def _frame_target_rot(self) -> Rotation:
        """Frame standing: post (z) vertical, bar (x) along ``bar_yaw``."""
        x = np.array([np.cos(self.bar_yaw), np.sin(self.bar_yaw), 0.0])
        return _frame_of(x, np.array([0.0, 0.0, 1.0]))

    def _p_settle(self):
        if self.phase_t >= 6:
            return "frame_pregrasp"
        return self._hold_here(OPEN, self.home_rot)

    def _p_frame_pregrasp(self):
        def goal():
            rot = self._frame_grasp_rot()
            return self.geom_pos(self._grip_g) - 0.07 * rot.as_matrix()[:, 2], rot

        a, done = self._joint_move(goal, OPEN)
        if done or self.phase_t > 90:
            return "frame_down"
        return a

    def _p_frame_down(self):
        rot = self._frame_grasp_rot()
        target = self.geom_pos(self._grip_g) - 0.004 * rot.as_matrix()[:, 2]
        if np.linalg.norm(target - self.eef_pos()) < 0.004 or self.phase_t > 40:
            return "frame_close"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=rot, max_speed=0.6)

    def _p_frame_close(self):
        return self._close_then("frame_lift")

    def _p_frame_lift(self):
        return self._lift_then(self.rs.frame, "frame_turn", missed="frame_regrasp")

    def _p_frame_regrasp(self):
        return self._reopen_then("frame_pregrasp")

    def _p_frame_turn(self):
        def goal():
            tip = self.site("frame_tip_site")
            target_rot = self._frame_target_rot()
            return self._hand_for(tip, self.frame_rot(), self.tube_top() + [0, 0, 0.06], target_rot)

        a, done = self._joint_move(goal, CLOSE, tol=0.02, rot_tol=0.08)
        if done or self.phase_t > 100:
            return "frame_carry"
        return a

    def _p_frame_carry(self):
        tip = self.site("frame_tip_site")
        target = self.tube_top() + [0, 0, 0.025]
        if np.linalg.norm(target - tip) < 0.004 or self.phase_t > 60:
            return "frame_align"
        return self._servo(tip, target, CLOSE, obj_rot=self.frame_rot(), obj_target=self._frame_target_rot(), max_speed=0.6)

    def _p_frame_align(self):
        tip = self.site("frame_tip_site")
        target = self.tube_top() + [0, 0, 0.02]
        xy = np.linalg.norm((target - tip)[:2])
        ok = xy < 0.0008 and self.frame_tilt() < np.deg2rad(0.8)
        self._mem["ok"] = self._mem.get("ok", 0) + 1 if ok else 0
        if self._mem["ok"] >= 3 or self.phase_t > 60:
            return "frame_insert"
        return self._servo(tip, target, CLOSE, obj_rot=self.frame_rot(), obj_target=self._frame_target_rot(), ki=0.2)

    def _p_frame_insert(self):
        tip = self.site("frame_tip_site")
        top = self.tube_top()
        goal_z = self.base_top_z() + 0.002
        # the target runs ahead of the tip by at most 1 cm: slow, servoed descent
        target = np.r_[top[:2], max(goal_z, tip[2] - 0.01)]
        hist = self._mem.setdefault("z", [])
        hist.append(tip[2])
        stalled = len(hist) > 8 and hist[-8] - hist[-1] < 0.001
        if tip[2] < goal_z + 0.01 or (stalled and self.rs._check_frame_assembled()) or self.phase_t > 80:
            return "frame_release"
        return self._servo(tip, target, CLOSE, obj_rot=self.frame_rot(), obj_target=self._frame_target_rot(), ki=0.2)

    def _p_frame_release(self):
        if self.phase_t >= 6:
            return "frame_retreat"
        return self._hold_here(OPEN)

    def _p_frame_retreat(self):
        return self._back_off(0.08, "tool_pregrasp")

    # ------------------------------------------------------------- stage 2: tool
    def _p_tool_pregrasp(self):
        y_t = self.tool_rot().as_matrix()[:, 1]
        grip = self.geom_pos(self._tool_grip_g)

        def goal():
            # the fingers may close along +y or -y of the tool: take the hand yaw whose
            # joint configuration keeps farther from the joint limits
            rot = self._mem.setdefault("rot", self._pick_tool_grasp(grip, y_t))
            return grip + [0, 0, 0.08], rot

        a, done = self._joint_move(goal, OPEN)
        if done or self.phase_t > 100:
            return "tool_down"
        return a

    def _pick_tool_grasp(self, grip, y_t) -> Rotation:
        best = None
        for sign in (1.0, -1.0):
            rot = self._down_grasp_rot(sign * y_t)
            q, err = self.kin.ik(grip + [0, 0, 0.08], rot, self.kin.q())
            score = (err > 1e-3, -self.kin.margin(q))
            if best is None or score < best[0]:
                best = (score, rot)
        return best[1]

    def _p_tool_down(self):
        if "rot" not in self._mem:
            self._mem["rot"] = self.eef_rot()
        target = self.geom_pos(self._tool_grip_g) + [0, 0, 0.002]
        if np.linalg.norm(target - self.eef_pos()) < 0.004 or self.phase_t > 40:
            return "tool_close"
        return self._servo(self.eef_pos(), target, OPEN, hand_target=self._mem["rot"], max_speed=0.6)

    def _p_tool_close(self):
        return self._close_then("tool_lift")

    def _p_tool_lift(self):
        return self._lift_then(self.rs.tool, "tool_turn", missed="tool_regrasp")

    def _p_tool_regrasp(self):
        return self._reopen_then("tool_pregrasp")

    # ------------------------------------------------- steps both objects share
    def _close_then(self, then: str):
        """Close the fingers in place for 8 steps, then ``then``."""
        if self.phase_t >= 8:
            return then
        return self._hold_here(CLOSE)

    def _lift_then(self, obj, then: str, *, missed: str):
        """Straight up to 1 m keeping the grasp's hand orientation; ``then`` if ``obj`` is
        held up there, else ``missed``."""
        if self.eef_pos()[2] > 0.97:
            return then if self.grasping(obj) else missed
        return self._servo(self.eef_pos(), np.r_[self.eef_pos()[:2], 1.0], CLOSE,
                           hand_target=self._mem.setdefault("r", self.eef_rot()))

    def _reopen_then(self, then: str):
        """A missed grasp: open and go back up for 10 steps, then ``then`` (try again)."""
        if self.phase_t >= 10:
            return then
        return self._servo(self.eef_pos(), np.r_[self.eef_pos()[:2], 1.0], OPEN, hand_target=self.eef_rot())

    def _p_tool_turn(self):
        def goal():
            pos, rot = self._bar_target(*self.thread_path[0])
            return self._hand_for(self.hole(), self.tool_rot(), pos + 0.02 * self.bar()[2], rot)

        a, done = self._joint_move(goal, CLOSE, tol=0.02, rot_tol=0.08)
        if done or self.phase_t > 100:
            return "tool_align"
        return a

    # Threading the big hole over the hook. Hook and bar end together are 1.95 cm tall,
    # the hole is 1.94 cm across its flats: a level ring cannot pass. Tilted ~60 degrees
    # (top toward the post) it can: the ring's top clears the hook while its bottom
    # goes under the bar's end; then it drops and straightens while it moves on.
    # Waypoints in bar coordinates: (tilt [deg], hole centre along the bar from its end
    # toward the post [cm], hole centre above the bar line [cm]). Found offline as the
    # widest path on the bar/hook and hole cross-sections (see tests/test_experts.py):
    # straight segments between them keep >= 2 mm between ring and frame.
    thread_path = (
        (40.0, -1.2, 1.8),
        (60.0, 0.2, 1.7),
        (60.0, 0.4, 0.5),
        (52.5, 0.4, 0.3),
        (42.5, 0.6, 0.1),
        (32.5, 0.75, -0.05),
        (22.5, 0.95, -0.15),
        (12.5, 1.1, -0.25),
        (0.0, 1.35, -0.35),
        (0.0, 3.0, 0.0),
    )

    def _bar_target(self, tilt_deg, along_cm, up_cm):
        """Hole-centre target and tool orientation for a point of ``thread_path``."""
        hang, u, up = self.bar()
        t = np.deg2rad(tilt_deg)
        c, s = np.cos(t), np.sin(t)
        rot = _frame_of(-(s * u + c * up), -(c * u - s * up))
        return hang + 0.01 * along_cm * u + 0.01 * up_cm * up, rot

    def _bar_coords(self):
        hang, u, up = self.bar()
        rel = self.hole() - hang
        return 100 * float(rel @ u), 100 * float(rel @ up)

    def _track_path(self, k, tol=0.0012, rot_tol=0.05, lag=0.003, rot_lag=0.12, ki=0.15):
        """Servo the hole onto a reference (tilt, along, up) that moves toward path point
        ``k`` (<= 1.5 degrees and 0.7 mm a step) only while the hole keeps up with it
        (within ``lag`` / ``rot_lag``). PI on the position; the integral carries over from
        one path point to the next. Returns (action, reached)."""
        goal = np.array(self.thread_path[k], dtype=np.float64)
        if self._ref is None:
            self._ref = np.array(self.thread_path[0], dtype=np.float64)
        ref = self._ref
        target, rot = self._bar_target(*ref)
        hole = self.hole()
        err = target - hole
        rerr = self._rot_err(rot, self.tool_rot())
        if np.linalg.norm(err) < lag and rerr < rot_lag:
            d = goal - ref
            n = max(abs(d[0]) / 1.5, np.linalg.norm(d[1:]) / 0.07, 1.0)
            ref += d / n
            target, rot = self._bar_target(*ref)
            err = target - hole
        self._integ = np.clip(self._integ + ki * err, -0.01, 0.01)
        a = self._servo(hole, hole + err + self._integ, CLOSE, obj_rot=self.tool_rot(), obj_target=rot,
                        max_speed=0.5, max_rot=0.3)
        at_goal = np.allclose(ref, goal)
        reached = at_goal and np.linalg.norm(err) < tol and self._rot_err(rot, self.tool_rot()) < rot_tol
        return a, reached

    def _p_tool_align(self):
        a, reached = self._track_path(0, tol=0.001, rot_tol=0.03)
        if reached or self.phase_t > 60:
            return "tool_thread"
        return a

    def _p_tool_thread(self):
        mem = self._mem
        if "started" not in mem:  # from path point 0 (after align or unjam)
            mem["started"] = True
            self._path_k = 1
        last = self._path_k == len(self.thread_path) - 1
        a, reached = self._track_path(self._path_k, tol=0.0012 if last else 0.0015, rot_tol=0.05 if last else 0.06)
        hist = mem.setdefault("hist", [])
        hist.append(self.hole())
        if reached:
            self._path_k += 1
            mem["hist"] = []
            if self._path_k >= len(self.thread_path):
                return "tool_release"
            return a
        stuck = len(hist) > 25 and np.linalg.norm(hist[-1] - hist[-26]) < 0.0005
        if stuck or len(hist) > 80:
            along, _ = self._bar_coords()
            if along > 1.5:  # past the hook: good enough to hang
                return "tool_release"
            self._thread_tries += 1
            return "tool_unjam"
        return a

    def _p_tool_unjam(self):
        # retrace the path back to its start (straight back could cut through the hook)
        # and try again
        k = self._mem.setdefault("k", max(self._path_k - 1, 0))
        a, reached = self._track_path(k, tol=0.002, rot_tol=0.08)
        if reached:
            if k == 0:
                return "tool_thread"
            self._mem["k"] = k - 1
        if self.phase_t > 120:
            return "tool_thread"
        return a

    def _p_tool_release(self):
        if self.phase_t >= 8:
            return "tool_retreat"
        return self._hold_here(OPEN)

    def _p_tool_retreat(self):
        return self._back_off(0.10, "done", budget=60)

    def _p_done(self):
        return self._hold_here(OPEN)
