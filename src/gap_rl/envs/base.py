"""A TorchRL ``EnvBase`` over a small simulator "backend" interface.

Each backend (robosuite, ManiSkill) turns its simulator's output into a plain
:class:`Frame`; this module turns frames into TensorDicts, builds the specs, derives
per-entity masks from segmentation ids and guards against garbage frames.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .stages import StageTracker, stages_for
from .tasks import PROPRIO_LAYOUTS, TaskSpec

__all__ = ["Frame", "SimTaskEnv", "GarbageFrameError", "proprio_vector"]


class GarbageFrameError(RuntimeError):
    """Rendered frames are implausible (e.g. numba cold-cache bug in robosuite)."""


@dataclass
class Frame:
    """One observation, simulator-agnostic (numpy arrays)."""

    images: dict[str, np.ndarray]  # our camera name -> uint8 [H, W, 3], upright
    segmentation: dict[str, np.ndarray] | None  # our camera name -> int [H, W]
    proprio: np.ndarray  # float [D]
    state: np.ndarray  # float64 [S]
    success: bool


def proprio_vector(spec: TaskSpec, eef_pos, eef_quat_xyzw, fingers, arm_joints) -> np.ndarray:
    """The ``"observation"`` vector of ``spec.proprio`` (see :class:`TaskSpec`), float32."""
    parts = [eef_pos, eef_quat_xyzw, fingers]
    if spec.proprio == "ee_joints":
        parts.append(arm_joints)
    elif spec.proprio != "ee":
        raise ValueError(f"task {spec.name!r}: unknown proprio layout {spec.proprio!r}; known: {list(PROPRIO_LAYOUTS)}")
    return np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts]).astype(np.float32)


class Backend:
    """Interface the simulator adapters implement (see robosuite_env / maniskill_env)."""

    spec: TaskSpec
    camera_names: tuple[str, ...]  # our names, in TaskSpec order

    def seed(self, seed: int) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def reset(self) -> Frame:  # pragma: no cover - interface
        raise NotImplementedError

    def observe(self) -> Frame:  # pragma: no cover - interface
        """Re-render the current state without stepping."""
        raise NotImplementedError

    def step(self, action: np.ndarray, render: bool = True) -> tuple[Frame, float]:  # pragma: no cover
        """One control step. ``render=False`` may skip rendering the cameras (their images
        and segmentations are then all zeros); a backend that cannot skip renders anyway."""
        raise NotImplementedError

    def entity_ids(self, camera: str) -> list[np.ndarray]:  # pragma: no cover
        """Segmentation ids of each entity (TaskSpec order) in ``camera``'s images."""
        raise NotImplementedError

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # pragma: no cover
        """World pose of each non-robot entity now (TaskSpec order): ``{entity: (position
        [3], quaternion w, x, y, z [4])}``, float64. An entity of several sources gets their
        mean position and its first source's orientation."""
        raise NotImplementedError

    def _present_sources(self, entity: str, known, what: str) -> tuple[str, ...]:
        """``entity``'s sources (``TaskSpec.entity_sources``), or a KeyError naming those
        missing from ``known`` (the simulator's ``what``)."""
        names = self.spec.entity_sources[entity]
        missing = [n for n in names if n not in known]
        if missing:
            raise KeyError(f"{self.spec.name}: entity {entity!r} sources {missing} are not {what} "
                           f"(known: {sorted(known)})")
        return names

    def state_dim(self) -> int:  # pragma: no cover
        raise NotImplementedError

    def stage_source(self):  # pragma: no cover - interface
        """What the task's stage checks read now (:mod:`gap_rl.envs.stages`): robosuite's
        task env, or ManiSkill's last ``evaluate()`` dict."""
        raise NotImplementedError

    def action_dim(self) -> int | None:
        """Size of the simulator's action vector, when the backend can tell (checked
        against ``TaskSpec.action_dim``)."""
        return None

    def hold_action(self, last_action: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """Our action that keeps the arm where ``last_action`` left it, with its gripper
        command: ``last_action`` itself for absolute targets, zero arm motion for deltas.
        (What a demo is padded with past its end, and what an expert sends past its plan.)"""
        raise NotImplementedError

    def still_action(self) -> np.ndarray:  # pragma: no cover - interface
        """Our action that keeps the arm where it is now, gripper open: what an expert sends
        before it has a plan, and the one action of a reset scene."""
        raise NotImplementedError

    def _checked_action(self, action: np.ndarray) -> np.ndarray:
        """``action`` as float32, or a ValueError naming the task when its shape is not
        ``[action_dim]``."""
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (self.action_dim(),):
            raise ValueError(f"{self.spec.name}: hold_action expects a {self.action_dim()}-D action, got shape {a.shape}")
        return a

    def rng_snapshot(self):
        """Opaque copy of the reset randomness, so a reset can be repeated exactly."""
        return None

    def rng_restore(self, snapshot) -> None:
        pass

    def close(self) -> None:
        pass


class SimTaskEnv(EnvBase):
    """TorchRL env for one :class:`TaskSpec` (batch size ``[]``).

    Keys: ``(cam, "pixels")`` uint8 [H,W,3]; ``(cam, "masks")`` bool [M,H,W] when
    ``masks=True``; ``"observation"`` float32 [D]; ``"state"`` float64 [S];
    ``"success"`` bool [1]; ``("stages", name)`` bool [1] for each stage of a task with
    stages (raised from the first step the stage held, see :mod:`gap_rl.envs.stages`;
    :attr:`stage_names` in order); ``"reward"``; ``done`` / ``terminated`` / ``truncated``.

    ``terminated`` is raised at the first successful step when
    ``terminate_on_success`` (the default; robomimic / ManiSkill "success once"
    evaluation), ``truncated`` when ``max_episode_steps`` is reached.

    ``render_frames`` (None: every frame) is a predicate on the step count since the
    reset: step ``t``'s cameras are rendered only when ``render_frames(t)`` is True (the
    reset frame always is). The frames it skips are all-zero images, for rollouts whose
    actor never reads them (:class:`gap_rl.policy.actor.ReplanFrames`).
    """

    batch_locked = True

    def __init__(
        self,
        backend: Backend,
        *,
        image_size: int,
        masks: bool,
        max_episode_steps: int,
        terminate_on_success: bool = True,
        check_frames: bool = True,
        device="cpu",
    ):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.backend = backend
        self.task = backend.spec
        self.image_size = int(image_size)
        self.masks = bool(masks)
        self.max_episode_steps = int(max_episode_steps)
        self.terminate_on_success = bool(terminate_on_success)
        self.check_frames = bool(check_frames)
        self.camera_names = tuple(backend.camera_names)
        self._elapsed = 0
        self.render_frames = None
        sim_actions = backend.action_dim()
        if sim_actions is not None and sim_actions != self.task.action_dim:
            raise ValueError(
                f"task {self.task.name!r}: TaskSpec.action_dim is {self.task.action_dim} but the simulator's "
                f"action has {sim_actions} entries; set action_dim={sim_actions} in the spec"
            )
        self._entity_ids = {c: backend.entity_ids(c) for c in self.camera_names} if masks else {}
        self._stages = StageTracker(stages_for(self.task))
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        h = w = self.image_size
        m = self.task.num_entities
        obs = {}
        for cam in self.camera_names:
            sub = {"pixels": Bounded(0, 255, shape=(h, w, 3), dtype=torch.uint8, device=self.device)}
            if self.masks:
                sub["masks"] = Categorical(2, shape=(m, h, w), dtype=torch.bool, device=self.device)
            obs[cam] = Composite(sub, device=self.device)
        obs["observation"] = Unbounded((self.task.proprio_dim,), dtype=torch.float32, device=self.device)
        obs["state"] = Unbounded((self.backend.state_dim(),), dtype=torch.float64, device=self.device)
        obs["success"] = Categorical(2, shape=(1,), dtype=torch.bool, device=self.device)
        if self.stage_names:
            obs["stages"] = Composite({name: Categorical(2, shape=(1,), dtype=torch.bool, device=self.device)
                                       for name in self.stage_names}, device=self.device)
        self.observation_spec = Composite(obs, device=self.device)
        self.action_spec = Bounded(-1.0, 1.0, shape=(self.task.action_dim,), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=self.device)
        flag = lambda: Categorical(2, shape=(1,), dtype=torch.bool, device=self.device)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), device=self.device)

    # ------------------------------------------------------------- conversion
    def _masks_of(self, cam: str, seg: np.ndarray) -> np.ndarray:
        return np.stack([np.isin(seg, ids) for ids in self._entity_ids[cam]], 0)

    def _frame_to_td(self, frame: Frame) -> TensorDict:
        td = TensorDict({}, batch_size=[], device=self.device)
        for cam in self.camera_names:
            td[cam, "pixels"] = torch.from_numpy(np.ascontiguousarray(frame.images[cam]))
            if self.masks:
                td[cam, "masks"] = torch.from_numpy(self._masks_of(cam, frame.segmentation[cam]))
        if frame.proprio.shape != (self.task.proprio_dim,):
            raise ValueError(
                f"task {self.task.name!r}: TaskSpec.proprio_dim is {self.task.proprio_dim} but the simulator's "
                f"proprio has shape {list(frame.proprio.shape)}; set proprio_dim={frame.proprio.size} in the spec"
            )
        td["observation"] = torch.as_tensor(frame.proprio, dtype=torch.float32)
        td["state"] = torch.as_tensor(frame.state, dtype=torch.float64)
        td["success"] = torch.tensor([bool(frame.success)])
        return td

    def _with_stages(self, td: TensorDict) -> TensorDict:
        """``td`` with ``"stages"`` after checking the stages on the simulator's state now."""
        if self.stage_names:
            flags = self._stages.update(self.backend.stage_source())
            td["stages"] = TensorDict({name: torch.tensor([bool(f)]) for name, f in zip(self.stage_names, flags)},
                                      batch_size=[], device=self.device)
        return td

    # ------------------------------------------------------------ frame check
    def _frame_problem(self, frame: Frame) -> str | None:
        imgs = [frame.images[c] for c in self.camera_names]
        for c, im in zip(self.camera_names, imgs):
            if im.max() == im.min():
                return f"camera {c!r} image is constant"
        if len(imgs) > 1 and np.array_equal(imgs[0], imgs[1]):
            return "agent-view image is identical to the wrist image"
        if frame.segmentation is not None:
            cam = self.camera_names[0]
            seg = frame.segmentation[cam]
            ids = self.backend.entity_ids(cam) if not self._entity_ids else self._entity_ids[cam]
            objects = ids[1:]  # everything but the robot
            if objects and not any(np.isin(seg, i).any() for i in objects):
                return f"no task object visible in the {cam!r} segmentation"
        return None

    def _checked_reset(self) -> Frame:
        """Reset; on an implausible frame re-render, then reset again, then raise."""
        snapshot = self.backend.rng_snapshot()
        frame = self.backend.reset()
        if not self.check_frames:
            return frame
        problems = []
        for attempt in range(6):
            problem = self._frame_problem(frame)
            if problem is None:
                if problems:
                    warnings.warn(f"{self.task.name}: recovered from bad frames after reset: {problems}")
                return frame
            problems.append(problem)
            if attempt % 2 == 0:
                frame = self.backend.observe()  # render the same state again
            else:  # same initial state again (same rng), fresh episode
                self.backend.rng_restore(snapshot)
                frame = self.backend.reset()
        seg = frame.segmentation[self.camera_names[0]] if frame.segmentation is not None else None
        ids = None if seg is None else np.unique(seg).tolist()
        raise GarbageFrameError(
            f"{self.task.name}: implausible rendered frames after reset ({problems}; agent-view "
            f"segmentation ids {ids}). With robosuite this is the cold-numba-cache bug: set "
            "NUMBA_CACHE_DIR to a persistent, warmed directory (the Makefile uses "
            "~/.cache/gap_rl/numba) or NUMBA_DISABLE_JIT=1; check_frames=False skips this check."
        )

    # ---------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        frame = self._checked_reset()
        self._elapsed = 0
        self._stages.reset()
        td = self._with_stages(self._frame_to_td(frame))
        false = torch.zeros(1, dtype=torch.bool)
        td["done"], td["terminated"], td["truncated"] = false, false.clone(), false.clone()
        return td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].detach().to("cpu", torch.float32).numpy()
        action = np.clip(action, -1.0, 1.0)
        self._elapsed += 1
        render = self.render_frames is None or bool(self.render_frames(self._elapsed))
        frame, reward = self.backend.step(action, render=render)
        td = self._with_stages(self._frame_to_td(frame))
        terminated = bool(frame.success) and self.terminate_on_success
        truncated = self._elapsed >= self.max_episode_steps and not terminated
        td["reward"] = torch.tensor([float(reward)], dtype=torch.float32)
        td["terminated"] = torch.tensor([terminated])
        td["truncated"] = torch.tensor([truncated])
        td["done"] = torch.tensor([terminated or truncated])
        return td

    def _set_seed(self, seed: int | None):
        if seed is not None:
            self.backend.seed(int(seed))
        return seed

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Seed the next reset and return ``seed + 1``, the seed for an env built alongside:
        env ``j`` of a TorchRL batched env seeded with ``s`` then starts from ``s + j``, the
        seed the serial evaluation gives its ``j``-th episode (TorchRL's default would
        return a hash of ``s``)."""
        self._set_seed(seed)
        return seed if seed is None or static_seed else int(seed) + 1

    @property
    def elapsed_steps(self) -> int:
        return self._elapsed

    @property
    def stage_names(self) -> tuple[str, ...]:
        """The task's stages, in order (the keys under ``"stages"``); ``()`` for a task without any."""
        return self._stages.names

    @property
    def stages_reached(self) -> dict[str, bool]:
        """Which stages this episode has reached so far (a copy)."""
        return dict(self._stages.reached)

    def close(self, *, raise_if_closed: bool = True):
        try:
            self.backend.close()
        finally:
            try:
                super().close(raise_if_closed=raise_if_closed)
            except TypeError:  # older signature
                super().close()
