"""Where frames come from: TorchRL rollouts, stored demos, video files.

Every source returns a :class:`Clip`: per camera, uint8 frames ``[T, H, W, 3]`` and
optionally bool masks ``[T, M, H, W]`` and entity names, which is what
:func:`gap_rl.viz.overlay.render_episode` and :func:`gap_rl.keypoint_metrics.keypoint_report`
consume once a :class:`~gap_rl.viz.predictor.KeypointPredictor` has added keypoints.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase


@dataclass
class Clip:
    """Frames of one episode (or video), per camera.

    Attributes:
        pixels: camera -> uint8 ``[T, H, W, 3]``.
        masks: camera -> bool ``[T, M, H, W]`` (cameras without masks are absent).
        entities: camera -> the M entity names, in mask order.
        first_step: the episode step of frame 0 (labels only).
        fps: a playback rate for videos made from it.
        name: a short description for labels and messages.
    """

    pixels: dict[str, torch.Tensor]
    masks: dict[str, torch.Tensor] = field(default_factory=dict)
    entities: dict[str, list[str]] = field(default_factory=dict)
    first_step: int = 0
    fps: float = 10.0
    name: str = ""

    def __len__(self) -> int:
        return len(next(iter(self.pixels.values()))) if self.pixels else 0

    @property
    def cameras(self) -> list[str]:
        return list(self.pixels)

    def select(self, cameras: Sequence[str] | None = None, start: int = 0, stop: int | None = None,
               stride: int = 1) -> "Clip":
        """A sub-clip: some cameras, frames ``start:stop:stride``."""
        if cameras is not None:
            missing = [c for c in cameras if c not in self.pixels]
            if missing:
                raise KeyError(f"{self.name or 'clip'}: no camera(s) {missing}; it has {self.cameras}")
        cams = list(cameras) if cameras is not None else self.cameras
        if start < 0 or start >= max(len(self), 1) or stride < 1:
            raise IndexError(
                f"{self.name or 'clip'}: cannot take frames {start}:{stop}:{stride} of a {len(self)}-step clip"
            )
        window = slice(start, stop, stride)
        return Clip(
            pixels={c: self.pixels[c][window] for c in cams},
            masks={c: self.masks[c][window] for c in cams if c in self.masks},
            entities={c: self.entities[c] for c in cams if c in self.entities},
            first_step=self.first_step + start,
            fps=self.fps / stride,
            name=self.name,
        )


def _camera_groups(td: TensorDictBase) -> list[str]:
    return [key for key in td.keys() if isinstance(td.get(key), TensorDictBase) and "pixels" in td.get(key).keys()]


def clip_from_tensordict(
    td: TensorDictBase,
    *,
    cameras: Sequence[str] | None = None,
    entities: Mapping[str, Sequence[str]] | None = None,
    include_last: bool = True,
    env_index: int = 0,
    fps: float = 10.0,
    name: str = "",
) -> Clip:
    """A clip from an episode TensorDict: a stored demo or a TorchRL rollout.

    Reads ``(cam, "pixels")`` and, when present, ``(cam, "masks")`` at the root. A
    rollout keeps step t's observation at the root and the one after its action under
    ``"next"``; with ``include_last`` the final ``("next", cam, ...)`` frame is appended,
    so a T-step rollout gives T + 1 frames. Batched rollouts ``[B, T]`` use env
    ``env_index``.
    """
    if td.batch_dims == 2:
        td = td[env_index]
    if td.batch_dims != 1:
        raise ValueError(f"expected an episode TensorDict with batch [T] (or [B, T]), got {td.batch_size}")
    cams = list(cameras) if cameras is not None else _camera_groups(td)
    if not cams:
        raise KeyError(f"{name or 'episode'}: no (cam, 'pixels') entries; keys are {sorted(map(str, td.keys(True, True)))}")
    keys = set(td.keys(include_nested=True))
    has_next = include_last and "next" in td.keys()
    pixels, masks = {}, {}
    for cam in cams:
        if (cam, "pixels") not in keys:
            raise KeyError(f"{name or 'episode'}: no entry ({cam!r}, 'pixels'); cameras present: {_camera_groups(td)}")
        for leaf, out in (("pixels", pixels), ("masks", masks)):
            if (cam, leaf) not in keys:
                continue
            value = td.get((cam, leaf))
            if has_next and ("next", cam, leaf) in keys:
                value = torch.cat([value, td.get(("next", cam, leaf))[-1:]])
            out[cam] = value.cpu()
        if pixels[cam].dtype != torch.uint8:
            raise TypeError(f"({cam!r}, 'pixels') must be uint8 [T, H, W, 3] (before ToTensorImage), got {pixels[cam].dtype}")
    lengths = {c: len(v) for c, v in {**pixels, **{f"{c} masks": m for c, m in masks.items()}}.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"{name or 'episode'}: frame counts differ: {lengths}")
    ents = {c: list(entities[c]) for c in cams if entities and c in entities}
    for cam, names in ents.items():
        if cam in masks and masks[cam].shape[1] != len(names):
            raise ValueError(f"camera {cam!r}: {masks[cam].shape[1]} masks but entity names {names}")
    return Clip(pixels=pixels, masks=masks, entities=ents, fps=fps, name=name)


def rollout_env(env, steps: int, *, actions: str = "random", seed: int | None = None) -> TensorDictBase:
    """``env.rollout(steps)`` with random actions (the action spec's ``rand``) or zeros.

    Stops early when the episode ends. ``seed`` seeds the env and torch first.
    """
    if actions not in ("random", "zero"):
        raise ValueError(f"actions must be 'random' or 'zero', got {actions!r}")
    if seed is not None:
        env.set_seed(seed)
        torch.manual_seed(seed)
    if actions == "random":
        return env.rollout(steps)
    spec = env.action_spec

    def zero_policy(td: TensorDictBase) -> TensorDictBase:
        td.set(env.action_key, spec.zero())
        return td

    return env.rollout(steps, policy=zero_policy)


def clip_from_env(
    task: str,
    steps: int,
    *,
    image_size: int = 84,
    actions: str = "random",
    seed: int | None = 0,
    cameras: Sequence[str] | None = None,
    env=None,
) -> Clip:
    """Roll out ``task`` (``gap_rl.envs.make_env(task, masks=True)``) for ``steps`` steps.

    ``env``: an already built env (then ``task`` only names it). The simulator is
    imported only here.
    """
    from gap_rl.envs import get_task, make_env

    spec = get_task(task)
    own = env is None
    if own:
        env = make_env(task, image_size=image_size, masks=True, seed=seed)
    try:
        td = rollout_env(env, steps, actions=actions, seed=None if own else seed)
    finally:
        if own:
            env.close()
    cams = list(cameras) if cameras is not None else None
    found = cams or _camera_groups(td)
    return clip_from_tensordict(
        td, cameras=cams, entities={c: list(spec.entities) for c in found},
        name=f"{task} rollout ({actions} actions, seed {seed})",
    )


def clip_from_demo(
    path: str | Path,
    demo: int = 0,
    *,
    cameras: Sequence[str] | None = None,
    with_masks: bool = True,
    fps: float = 20.0,
) -> Clip:
    """Demo number ``demo`` (position in numeric order) of a robomimic-layout HDF5 file."""
    from gap_rl.data import dataset_info, list_demos

    path = Path(path)
    names = list_demos(path)
    if not 0 <= demo < len(names):
        raise IndexError(f"{path}: demo index {demo} out of range; the file has {len(names)} complete demos")
    info = dataset_info(path)
    episode = _read_single_demo(path, names[demo], cameras, with_masks)
    return clip_from_tensordict(
        episode, cameras=cameras, entities=info["mask_entities"], include_last=False, fps=fps,
        name=f"{path.name} {names[demo]}",
    )


def _read_single_demo(path: Path, demo_name: str, cameras, with_masks: bool) -> TensorDictBase:
    # read_demos selects the first N demos; reading demo k alone goes through the module's
    # per-demo reader so a late demo does not load every earlier one.
    import h5py

    from gap_rl.data import DEFAULT_CAMERA_MAP, hdf5_reader

    camera_map = dict(DEFAULT_CAMERA_MAP)
    with h5py.File(path, "r") as f:
        obs = f["data"][demo_name].get("obs")
        if obs is None:
            raise KeyError(f"{path}: data/{demo_name} has no 'obs' group")
        if cameras is None:
            cams = hdf5_reader._cameras_in(obs, camera_map)
        else:
            cams = {cam: camera_map.get(cam, cam) for cam in cameras}
        mask_flag = bool(with_masks) and any(f"{sim}_masks" in obs for sim in cams.values())
        return hdf5_reader._read_one(f, path, demo_name, cams, mask_flag, (), camera_map, False)


def clip_from_video(
    path: str | Path,
    camera: str,
    *,
    start: int = 0,
    max_frames: int | None = None,
    stride: int = 1,
    size: int | None = 224,
    crop: str = "center",
) -> Clip:
    """A video file as a one-camera clip (no masks); see :func:`gap_rl.viz.media.read_video`."""
    from gap_rl.viz.media import read_video

    frames, fps = read_video(path, start=start, max_frames=max_frames, stride=stride, size=size, crop=crop)
    return Clip(pixels={camera: torch.from_numpy(np.ascontiguousarray(frames))}, first_step=start,
                fps=fps, name=Path(path).name)
