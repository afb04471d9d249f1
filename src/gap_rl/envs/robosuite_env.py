"""robosuite (RoboMimic tasks) backend.

Panda, OSC_POSE delta controller (robosuite's default for Panda), 20 Hz. Action
(7-D, [-1, 1]): ``[dx, dy, dz]`` scaled to 5 cm, axis-angle ``[rx, ry, rz]`` scaled to
0.5 rad, gripper (-1 open, +1 close). Proprio (9-D): eef pos (3), eef quat xyzw (4),
gripper qpos (2). "robot" mask = arm + gripper + mount (the mount is rigid with the
arm's base and visible in the agent view).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET

import numpy as np

from .base import Backend, Frame, proprio_vector
from .tasks import TaskSpec

__all__ = ["RobosuiteBackend"]


def _quality_processor(shadow_size: int):
    """XML processor: cheaper shadows and no offscreen multisampling."""

    def process(xml: str) -> str:
        root = ET.fromstring(xml)
        visual = root.find("visual")
        if visual is None:
            visual = ET.SubElement(root, "visual")
        quality = visual.find("quality")
        if quality is None:
            quality = ET.SubElement(visual, "quality")
        quality.set("shadowsize", str(int(shadow_size)))
        quality.set("offsamples", "0")
        return ET.tostring(root, encoding="unicode")

    return process


class _FreedGLResource:
    """Stands in for a render context's freed MuJoCo/EGL contexts, so that robosuite's
    ``MjRenderContext.__del__``, run later by the garbage collector, frees nothing twice."""

    def free(self) -> None:
        pass

    def make_current(self) -> None:
        raise RuntimeError("this robosuite render context was freed when its model was rebuilt")


def _free_render_context(sim) -> None:
    """Free ``sim``'s offscreen render context now, with its own GL context current.

    robosuite leaves the context of a destroyed sim (a rebuilt model, a closed env) to the
    garbage collector, which may run it in the middle of a later episode; its ``__del__``
    then frees MuJoCo's GL objects while another context is current and releases the
    thread's context, and every frame after that is garbage (seen as evaluations that
    failed every episode while running faster than the bare simulator). Freed here,
    deterministically, that cannot happen.
    """
    ctx = getattr(sim, "_render_context_offscreen", None)
    if ctx is None or isinstance(ctx.gl_ctx, _FreedGLResource):
        return
    ctx.gl_ctx.make_current()
    ctx.con.free()
    ctx.gl_ctx.free()
    ctx.con, ctx.gl_ctx = _FreedGLResource(), _FreedGLResource()


def _free_contexts_when_replacing_sims(env) -> None:
    """Make ``env`` free a sim's render context (:func:`_free_render_context`) whenever it
    lets go of that sim: when a hard reset builds the new model's sim (robosuite's default
    ``renderer="mjviewer"`` skips ``_destroy_sim`` there and just replaces ``env.sim``) and
    when ``close()`` destroys it."""
    initialize, destroy = env._initialize_sim, env._destroy_sim

    def free_current_sim():
        if getattr(env, "sim", None) is not None:
            _free_render_context(env.sim)

    def initialize_sim(*args, **kwargs):
        free_current_sim()
        return initialize(*args, **kwargs)

    def destroy_sim():
        free_current_sim()
        destroy()

    env._initialize_sim, env._destroy_sim = initialize_sim, destroy_sim


def _table_color_processor(rgba):
    """XML processor: plain (untextured) table top of colour ``rgba``."""
    rgba_str = " ".join(f"{float(v):g}" for v in rgba)

    def process(xml: str) -> str:
        root = ET.fromstring(xml)
        hit = False
        for mat in root.iter("material"):
            if "table_ceramic" in mat.get("name", ""):
                mat.attrib.pop("texture", None)
                mat.set("rgba", rgba_str)
                mat.set("specular", "0.1")
                hit = True
        if not hit:
            raise RuntimeError("table colour: no 'table_ceramic' material in the model xml")
        return ET.tostring(root, encoding="unicode")

    return process


class _RenderGate:
    """A robosuite camera sensor that renders only while its backend renders
    (``RobosuiteBackend.step(..., render=False)`` turns that off for one step) and
    otherwise returns zeros shaped like its output. The sensor's timing (robosuite samples a
    camera once per control step) is untouched, so the frames it does render are the ones
    an always-rendering env would give."""

    def __init__(self, sensor, backend: "RobosuiteBackend"):
        self.sensor, self.backend = sensor, backend
        self.__modality__ = sensor.__modality__  # robosuite's sensor decorator marks this
        self._blank = None

    def __call__(self, obs_cache):
        if self.backend.rendering or self._blank is None:
            out = self.sensor(obs_cache)
            if self._blank is None:  # a camera's output shape is fixed (a hard reset builds new gates)
                self._blank = np.zeros_like(out)
            return out
        return self._blank


class RobosuiteBackend(Backend):
    def __init__(
        self,
        spec: TaskSpec,
        *,
        image_size: int,
        masks: bool,
        horizon: int,
        render_speedups: bool = True,
        shadow_size: int = 1024,
        hard_reset: bool = False,
        seed: int | None = None,
        **suite_kwargs,
    ):
        import mujoco
        import robosuite
        import robosuite.macros as macros

        macros.IMAGE_CONVENTION = "opencv"  # upright images
        self.spec = spec
        self.camera_names = tuple(spec.cameras)
        self._sim_cams = [spec.cameras[c] for c in self.camera_names]
        self._masks = masks
        self._render_speedups = render_speedups
        self._mujoco = mujoco
        kwargs = dict(
            robots="Panda",
            has_renderer=False,
            has_offscreen_renderer=True,
            use_camera_obs=True,
            use_object_obs=True,
            camera_names=self._sim_cams,
            camera_heights=image_size,
            camera_widths=image_size,
            camera_segmentations="instance" if masks else None,
            control_freq=20,
            horizon=horizon,
            ignore_done=True,  # the TorchRL wrapper handles truncation
            reward_shaping=False,
            hard_reset=True,
            seed=seed,
        )
        kwargs.update(dict(spec.sim_kwargs))
        kwargs.update(suite_kwargs)
        self.env = robosuite.make(spec.sim_id, **kwargs)
        _free_contexts_when_replacing_sims(self.env)
        processors = []
        if render_speedups:
            processors.append(_quality_processor(shadow_size))
        if spec.table_color is not None:
            processors.append(_table_color_processor(spec.table_color))
        for p in processors:
            self.env.set_xml_processor(p)
        if processors:  # rebuild the model once so the processors apply
            self.env.reset()
        self.env.hard_reset = hard_reset
        if seed is not None:
            self.seed(seed)
        self._obs = None
        self.rendering = True  # False only inside step(..., render=False)
        self._gate_cameras()
        self._instance_names = list(self.env.model.instances_to_ids)

    def hold_action(self, last_action: np.ndarray) -> np.ndarray:
        last = self._checked_action(last_action)
        held = np.zeros_like(last)  # OSC_POSE deltas: no motion
        held[-1] = last[-1]
        return held

    def still_action(self) -> np.ndarray:
        return self.hold_action(np.r_[np.zeros(self.action_dim() - 1), -1.0])  # gripper -1: open

    # ----------------------------------------------------------------- names
    def robot_instance_names(self) -> list[str]:
        robot = self.env.robots[0]
        names = {robot.robot_model.name}
        base = getattr(robot.robot_model, "base", None)
        if base is not None:
            names.add(base.name)
        grippers = robot.gripper.values() if isinstance(robot.gripper, dict) else [robot.gripper]
        names.update(g.name for g in grippers)
        return [n for n in self._instance_names if n in names]

    def entity_ids(self, camera: str) -> list[np.ndarray]:
        index = {n: i + 1 for i, n in enumerate(self._instance_names)}  # 0 = background
        out = []
        for ent in self.spec.entities:
            names = self.robot_instance_names() if ent == "robot" else self.spec.entity_sources[ent]
            missing = [n for n in names if n not in index]
            if missing or not names:
                raise KeyError(f"{self.spec.name}: entity {ent!r}: no instance {missing} in {self._instance_names}")
            out.append(np.array([index[n] for n in names], dtype=np.int64))
        return out

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        objects = {o.name: o for o in self.env.model.mujoco_objects}
        sim = self.env.sim
        out = {}
        for ent in self.spec.entities[1:]:
            names = self._present_sources(ent, objects, "scene objects")
            bodies = [sim.model.body_name2id(objects[n].root_body) for n in names]
            out[ent] = (np.mean([sim.data.body_xpos[b] for b in bodies], axis=0).astype(np.float64),
                        np.array(sim.data.body_xquat[bodies[0]], dtype=np.float64))
        return out

    def state_dim(self) -> int:
        return int(self.env.sim.get_state().flatten().shape[0])

    def action_dim(self) -> int:
        return int(self.env.action_dim)

    def stage_source(self):
        return self.env

    # ------------------------------------------------------------------ sim
    def seed(self, seed: int) -> None:
        # re-seed in place: placement samplers and robot init hold this generator
        self.env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state

    def rng_snapshot(self):
        return copy.deepcopy(self.env.rng.bit_generator.state)

    def rng_restore(self, snapshot) -> None:
        self.env.rng.bit_generator.state = snapshot

    def _after_reset(self) -> None:
        if self._render_speedups:
            ctx = self.env.sim._render_context_offscreen
            flag = self._mujoco.mjtRndFlag.mjRND_REFLECTION
            if ctx is not None and ctx.scn.flags[flag]:
                ctx.scn.flags[flag] = 0
                return True  # these observations had reflections: render again
        return False

    def _frame(self, obs: dict) -> Frame:
        images = {c: obs[f"{s}_image"] for c, s in zip(self.camera_names, self._sim_cams)}
        seg = None
        if self._masks:
            seg = {c: obs[f"{s}_segmentation_instance"][..., 0] for c, s in zip(self.camera_names, self._sim_cams)}
        proprio = proprio_vector(self.spec, obs["robot0_eef_pos"], obs["robot0_eef_quat"],
                                 obs["robot0_gripper_qpos"], obs["robot0_joint_pos"])
        return Frame(
            images=images,
            segmentation=seg,
            proprio=proprio,
            state=self.env.sim.get_state().flatten().astype(np.float64),
            success=bool(self.env._check_success()),
        )

    def _gate_cameras(self) -> None:
        """Put a :class:`_RenderGate` around each camera sensor that lacks one (a hard
        reset builds new sensors)."""
        for name, observable in self.env._observables.items():
            if observable.modality == "image" and not isinstance(observable._sensor, _RenderGate):
                self.env.modify_observable(name, "sensor", _RenderGate(observable._sensor, self))

    def _render_here(self) -> None:
        """Make this env's GL context current: robosuite renders into whichever context
        is current, and another env in the process (a ``SerialEnv``) may have made its own."""
        ctx = self.env.sim._render_context_offscreen
        if ctx is not None:
            ctx.gl_ctx.make_current()

    def reset(self) -> Frame:
        self._render_here()  # a hard reset then replaces it with the new model's, made current
        obs = self.env.reset()
        self._gate_cameras()
        if self._after_reset():
            obs = self.env._get_observations(force_update=True)
        return self._frame(obs)

    def observe(self) -> Frame:
        self._render_here()
        return self._frame(self.env._get_observations(force_update=True))

    def step(self, action: np.ndarray, render: bool = True) -> tuple[Frame, float]:
        self._render_here()
        self.rendering = render
        try:
            obs, reward, _, _ = self.env.step(np.asarray(action, dtype=np.float64))
        finally:
            self.rendering = True
        return self._frame(obs), float(reward)

    def close(self) -> None:
        try:
            self.env.close()
        except Exception:  # noqa: BLE001 - best effort on teardown
            pass
