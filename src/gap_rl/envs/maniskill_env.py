"""ManiSkill3 backend (CPU physics, CPU/Vulkan rendering).

Robot: ``panda_wristcam_lite`` = ManiSkill's ``panda_wristcam`` (same URDF, same
hand-camera mount and collision) without the 425k-triangle camera visual mesh, which
halves render speed; the table scene is initialised exactly as for ``panda_wristcam``.

Control: ``pd_joint_pos`` (absolute joint targets) unless the task's ``sim_kwargs`` name
another ``control_mode`` (``stack_cube_ee``: ``pd_ee_delta_pose``). ``pd_joint_pos`` is
what ManiSkill's motion-planning solutions emit; for another mode the expert converts
them (:mod:`gap_rl.envs.experts.maniskill`). Our action ([-1, 1]) is the controller's
action rescaled linearly from its bounds: for ``pd_joint_pos`` 7 arm joints (joint
limits) and the gripper (-1 closed, +1 open), 8-D; for ``pd_ee_delta_pose`` the
controller's own normalised action, 7-D.
Proprio (``TaskSpec.proprio``): TCP position (3), TCP quaternion xyzw (4), finger qpos
(2), 9-D; with ``"ee_joints"`` (``stack_cube_joints``) the 7 arm joint positions follow,
16-D: the state the absolute joint targets are set against.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import types
from pathlib import Path

import numpy as np
import torch

from .base import Backend, Frame, proprio_vector
from .tasks import TaskSpec

JOINT_TARGET_MODE = "pd_joint_pos"  # the motion planner's controller: absolute arm joint targets

__all__ = ["ManiSkillBackend", "LITE_ROBOT_UID", "lite_robot_uid"]

LITE_ROBOT_UID = "panda_wristcam_lite"
_STOCK_UID = "panda_wristcam"
_registered = False


def _asset_dir(install: Path) -> Path:
    """Where the lite robot of the ManiSkill robot folder ``install`` lives: one folder per
    install, so venvs sharing the cache (a CI clone beside the work tree) never share links."""
    root = os.environ.get("GAP_RL_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "gap_rl"))
    tag = hashlib.sha256(str(install.resolve()).encode()).hexdigest()[:12]
    return Path(root) / "maniskill_robots" / tag


def _write_lite_urdf(src_urdf: str) -> str:
    """A copy of the stock URDF without the camera visual (mesh dirs symlinked)."""
    import xml.etree.ElementTree as ET

    src = Path(src_urdf)
    out_dir = _asset_dir(src.parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = ET.parse(src).getroot()
    for link in root.iter("link"):
        if link.get("name") == "camera_link":
            for vis in link.findall("visual"):
                link.remove(vis)
    out = out_dir / (src.stem + "_lite.urdf")
    tmp = out.with_suffix(f".tmp{os.getpid()}")
    ET.ElementTree(root).write(tmp)
    os.replace(tmp, out)
    # the SRDF (collision pairs) is read next to the URDF by mplib and ManiSkill
    srdf = src.with_suffix(".srdf")
    if srdf.exists():
        shutil.copyfile(srdf, out.with_suffix(".srdf"))
    # Mesh folders: links into this ManiSkill install. The cache outlives installs (a venv
    # deleted and made again elsewhere), so a link that points elsewhere is replaced, atomically.
    for sub in ("franka_description", "realsense2_description"):
        link_path, target = out_dir / sub, src.parent / sub
        if link_path.is_symlink() and os.readlink(link_path) == str(target):
            continue
        if link_path.exists() and not link_path.is_symlink():
            continue  # a real folder someone put there: theirs
        tmp_link = out_dir / f".{sub}.tmp{os.getpid()}"
        tmp_link.unlink(missing_ok=True)
        tmp_link.symlink_to(target, target_is_directory=True)
        os.replace(tmp_link, link_path)
    return str(out)


def lite_robot_uid() -> str:
    """Register (once) and return the uid of the Panda wrist-camera variant without mesh."""
    global _registered
    if not _registered:
        from mani_skill.agents.registration import REGISTERED_AGENTS, register_agent
        from mani_skill.agents.robots.panda.panda_wristcam import PandaWristCam

        if LITE_ROBOT_UID not in REGISTERED_AGENTS:
            lite_urdf = _write_lite_urdf(PandaWristCam.urdf_path)

            class PandaWristCamLite(PandaWristCam):
                uid = LITE_ROBOT_UID
                urdf_path = lite_urdf

            register_agent()(PandaWristCamLite)
        _registered = True
    return LITE_ROBOT_UID


def _patch_table_scene_init(base_env) -> None:
    """Make the table scene initialise our robot as it initialises ``panda_wristcam``.

    TableSceneBuilder branches on ``env.robot_uids``; an unknown uid is silently left
    at zero joint positions. We run the stock code with the stock uid in place.
    """
    scene = getattr(base_env, "table_scene", None)
    if scene is None or getattr(scene, "_gap_rl_patched", False):
        return
    original = scene.initialize

    def initialize(self, env_idx, *args, **kwargs):
        uid = base_env.robot_uids
        base_env.robot_uids = _STOCK_UID
        try:
            return original(env_idx, *args, **kwargs)
        finally:
            base_env.robot_uids = uid

    scene.initialize = types.MethodType(initialize, scene)
    scene._gap_rl_patched = True


def _paint_table(base_env, rgba) -> None:
    """Replace the table's textured material by a plain colour."""
    import sapien

    table = base_env.table_scene.table
    for ent in table._objs:
        body = ent.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is None:
            continue
        for shape in body.render_shapes:
            for part in shape.parts:
                mat = part.material
                mat.base_color_texture = None
                mat.base_color = list(rgba)


class ManiSkillBackend(Backend):
    def __init__(
        self,
        spec: TaskSpec,
        *,
        image_size: int,
        masks: bool,
        seed: int | None = None,
        robot_uids: str | None = None,
        render_backend: str = "cpu",
        **make_kwargs,
    ):
        import gymnasium as gym
        import mani_skill.envs  # noqa: F401 - registers the tasks

        self.spec = spec
        self.camera_names = tuple(spec.cameras)
        self._sim_cams = [spec.cameras[c] for c in self.camera_names]
        self._masks = masks
        self.robot_uid = robot_uids or lite_robot_uid()
        kwargs = dict(
            obs_mode="rgb+segmentation" if masks else "rgb",
            control_mode="pd_joint_pos",
            robot_uids=self.robot_uid,
            sim_backend="cpu",
            render_backend=render_backend,
            reward_mode="sparse",
            sensor_configs=dict(
                width=image_size, height=image_size,
                **{spec.cameras[cam]: {"fov": fov} for cam, fov in spec.camera_fov.items()},
            ),
        )
        kwargs.update(dict(spec.sim_kwargs))
        kwargs.update(make_kwargs)
        self.make_kwargs = kwargs
        self.gym_env = gym.make(spec.sim_id, **kwargs)
        self.env = self.gym_env.unwrapped  # we do our own time limit
        if self.robot_uid != _STOCK_UID:
            _patch_table_scene_init(self.env)
        if spec.table_color is not None:
            _paint_table(self.env, spec.table_color)
        space = self.env.single_action_space
        self.action_low = np.asarray(space.low, dtype=np.float64)
        self.action_high = np.asarray(space.high, dtype=np.float64)
        self._pending_seed = seed
        self._blank = None  # zero images (and masks) shaped like a rendered frame
        self._info: dict = {}  # the last evaluate() dict (the stage checks read it)

    # ------------------------------------------------------------- actions
    def to_sim_action(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return self.action_low + (a + 1.0) * 0.5 * (self.action_high - self.action_low)

    def from_sim_action(self, raw: np.ndarray) -> np.ndarray:
        raw = np.asarray(raw, dtype=np.float64)
        a = 2.0 * (raw - self.action_low) / (self.action_high - self.action_low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    @property
    def control_mode(self) -> str:
        return self.make_kwargs["control_mode"]

    def hold_action(self, last_action: np.ndarray) -> np.ndarray:
        last = self._checked_action(last_action)
        if not any(word in self.control_mode for word in ("delta", "vel")):
            return last.copy()  # an absolute target: sending it again holds the pose
        held = self.from_sim_action(np.zeros(self.action_dim()))  # zero delta / velocity, in our [-1, 1]
        held[-1] = last[-1]
        return held

    def still_action(self) -> np.ndarray:
        if self.control_mode == JOINT_TARGET_MODE:  # absolute joint targets: where the arm is
            arm = self.env.agent.robot.get_qpos()[0, :7].cpu().numpy()
            return self.from_sim_action(np.r_[arm, 1.0])
        return self.hold_action(np.ones(self.action_dim(), dtype=np.float32))  # gripper +1: open

    # --------------------------------------------------------------- names
    def robot_link_names(self) -> set[str]:
        return {link.name for link in self.env.agent.robot.get_links()}

    def entity_ids(self, camera: str) -> list[np.ndarray]:
        from mani_skill.utils.structs import Link

        id_map = self.env.segmentation_id_map
        robot_links = self.robot_link_names()
        out = []
        for ent in self.spec.entities:
            if ent == "robot":
                ids = [i for i, o in id_map.items() if isinstance(o, Link) and o.name in robot_links]
            else:
                names = set(self.spec.entity_sources[ent])
                ids = [i for i, o in id_map.items() if o.name in names and not isinstance(o, Link)]
            if not ids:
                known = sorted(o.name for o in id_map.values())
                raise KeyError(f"{self.spec.name}: entity {ent!r} not found in segmentation_id_map {known}")
            out.append(np.array(sorted(ids), dtype=np.int64))
        return out

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        actors = self.env.scene.actors
        out = {}
        for ent in self.spec.entities[1:]:
            poses = [actors[n].pose for n in self._present_sources(ent, actors, "scene actors")]
            out[ent] = (np.mean([p.p[0].cpu().numpy() for p in poses], axis=0).astype(np.float64),
                        poses[0].q[0].cpu().numpy().astype(np.float64))
        return out

    def state_dim(self) -> int:
        return int(self.env.get_state().reshape(-1).shape[0])

    def action_dim(self) -> int:
        return int(self.action_low.shape[0])

    # ----------------------------------------------------------------- sim
    def seed(self, seed: int) -> None:
        self._pending_seed = int(seed)

    def rng_snapshot(self):
        return self._pending_seed

    def rng_restore(self, snapshot) -> None:
        self._pending_seed = snapshot

    def _frame(self, obs: dict, success) -> Frame:
        if "sensor_data" in obs:
            sensors = obs["sensor_data"]
            images = {c: sensors[s]["rgb"][0].cpu().numpy() for c, s in zip(self.camera_names, self._sim_cams)}
            seg = None
            if self._masks:
                seg = {
                    c: sensors[s]["segmentation"][0, ..., 0].cpu().numpy().astype(np.int64)
                    for c, s in zip(self.camera_names, self._sim_cams)
                }
            if self._blank is None:  # a camera's output shape is fixed: build the blanks once
                self._blank = (
                    {c: np.zeros_like(im) for c, im in images.items()},
                    None if seg is None else {c: np.zeros_like(m) for c, m in seg.items()},
                )
        else:  # a step taken with the cameras off (see ``step``)
            images, seg = self._blank
        tcp = obs["extra"]["tcp_pose"][0].cpu().numpy().astype(np.float64)  # p (3), q wxyz (4)
        quat_xyzw = np.concatenate([tcp[4:7], tcp[3:4]])
        qpos = obs["agent"]["qpos"][0].cpu().numpy()  # arm joints, then the two fingers
        proprio = proprio_vector(self.spec, tcp[:3], quat_xyzw, qpos[-2:], qpos[:-2])
        state = self.env.get_state().reshape(-1).cpu().numpy().astype(np.float64)
        return Frame(images, seg, proprio, state, bool(torch.as_tensor(success).reshape(-1)[0]))

    def _success_now(self):
        self._info = self.env.evaluate()
        return self._info.get("success", torch.zeros(1, dtype=torch.bool))

    def stage_source(self) -> dict:
        return self._info

    def reset(self) -> Frame:
        _patch_table_scene_init(self.env) if self.robot_uid != _STOCK_UID else None
        seed, self._pending_seed = self._pending_seed, None
        obs, _ = self.env.reset(seed=seed)
        return self._frame(obs, self._success_now())

    def observe(self) -> Frame:
        return self._frame(self.env.get_obs(), self._success_now())

    def step(self, action: np.ndarray, render: bool = True) -> tuple[Frame, float]:
        """``render=False`` takes the step with the cameras off; its frame's images (and
        masks) are zeros shaped like the rendered ones. Physics, success and the
        sparse reward do not depend on rendering, so the frames rendered later are those
        an always-rendering env would give."""
        raw = torch.as_tensor(self.to_sim_action(action), dtype=torch.float32)[None]
        if render:
            obs, reward, _, _, info = self.env.step(raw)
        else:
            # ManiSkill (pinned 3.0.1) builds the step's observation from ``_obs_mode``: in
            # "state_dict" it skips the sensor capture and returns only the agent and extra
            # entries, which is all a frame without images needs.
            visual_mode, self.env._obs_mode = self.env._obs_mode, "state_dict"
            try:
                obs, reward, _, _, info = self.env.step(raw)
            finally:
                self.env._obs_mode = visual_mode
        self._info = info  # the step's evaluate() dict
        return self._frame(obs, info["success"]), float(torch.as_tensor(reward).reshape(-1)[0])

    def close(self) -> None:
        try:
            self.gym_env.close()
        except Exception:  # noqa: BLE001
            pass
