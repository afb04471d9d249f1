"""robosuite waypoint experts (Lift, Can, Square): phase machines on the OSC_POSE delta
action that read object poses from ``env.backend.env.sim``."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from gap_rl.envs.experts.base import CLOSE, OPEN, POS_SCALE, ROT_SCALE, Expert


def _yaw_rotation(yaw: float) -> Rotation:
    return Rotation.from_euler("z", yaw)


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

        def grasp_rot():
            axis = handle() - center()
            yaw = np.arctan2(axis[1], axis[0]) + self.yaw_offset
            # the fingers are symmetric under a half turn: of the two hand yaws take the
            # one in [-60, 120) degrees from home; the wrist (last joint, 0.8 rad at home,
            # limits +-2.9) has more room for counter-clockwise turns
            delta = (yaw - home_yaw + np.pi / 3) % np.pi - np.pi / 3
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
            # bring the nut (not the hand) down to just above the table, at most 1 cm a
            # step (faster, the hand drifts sideways and the nut jams on the peg)
            return self.eef_pos()[2] + max(table_z + 0.01 - center()[2], -0.01)

        def descend():
            # go down only as fast as the hand stays over the handle: a fast descent lets
            # the hand drift ~1 cm sideways and the fingertips land on the nut's ring
            goal = handle() + [0, 0, -0.005]
            target = goal.copy()
            if np.linalg.norm(goal[:2] - self.eef_pos()[:2]) > 0.003:
                target[2] = max(goal[2], self.eef_pos()[2] - 0.01)
            self._last_gripper = OPEN
            done = np.linalg.norm(goal - self.eef_pos()) < 0.006
            return self._pose_action(target, grasp_rot(), OPEN, 0.5), done

        return [
            ("settle", self._hold(OPEN, 10), 10),
            ("above", self._goto(lambda: handle() + [0, 0, 0.08], OPEN, tol=0.004, rot_fn=grasp_rot, rot_tol=0.05), 80),
            ("descend", descend, 60),
            ("grasp", self._hold(CLOSE, 10, rot_fn=grasp_rot), 12),
            ("up", self._goto(lambda: np.r_[self.eef_pos()[:2], carry_z], CLOSE, tol=0.03), 60),
            ("move", carry(lambda: carry_z, 0.01, False), 80),
            ("align", carry(lambda: carry_z, 0.003, True), 60),
            ("lower", carry(lower_z, 0.004, True, lambda: center()[2] < table_z + 0.03), 80),
            ("release", self._hold(OPEN, 8, rot_fn=lambda: self.eef_rot()), 10),
            ("retreat", self._goto(lambda: np.r_[self.eef_pos()[:2], carry_z], OPEN, tol=0.02, rot_fn=lambda: self.eef_rot()), 60),
        ]
