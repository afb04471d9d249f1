"""Reading demonstrations in the robomimic HDF5 layout (see :mod:`gap_rl.data.hdf5`):
files written by :class:`gap_rl.data.hdf5_writer.DemoWriter` and robomimic's own.

Partial demo groups (an interrupted write) are skipped with a warning. Every error
names the file and the key; NaN or Inf in actions, proprio or states is refused
(:class:`DemoDataError` with the demo, the dataset and the first bad index).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import h5py
import numpy as np
import torch
from tensordict import TensorDict

from ._common import DemoDataError, DemoKeyError, check_finite, select_names, sort_numbered
from ._hdf5_common import (
    DEFAULT_CAMERA_MAP,
    DEMO_PREFIX,
    PROPRIO_KEY,
    ROBOMIMIC_PROPRIO_KEYS,
    demo_len,
    is_complete,
    open_h5,
)

__all__ = ["dataset_info", "list_demos", "read_demos"]


def _complete_demo_names(f: h5py.File, path, filter_key: str | None = None) -> list[str]:
    if "data" not in f:
        raise DemoKeyError(path, "no 'data' group: not a robomimic-layout demo file (or empty)", key="data")
    data = f["data"]
    gap_rl_file = "gap_rl_format" in data.attrs
    names = sort_numbered(list(data.keys()), DEMO_PREFIX)
    partial = [n for n in names if not is_complete(data[n], gap_rl_file)]
    if partial:
        warnings.warn(
            f"{path}: skipping partial demo group(s) {partial} (interrupted write; reopening the "
            f"file with DemoWriter removes them)",
            stacklevel=3,
        )
        names = [n for n in names if n not in partial]
    if filter_key is not None:
        mask_key = f"mask/{filter_key}"
        if mask_key not in f:
            raise DemoKeyError(path, f"no filter key {filter_key!r}", key=mask_key)
        wanted = {v.decode() if isinstance(v, bytes) else str(v) for v in f[mask_key][()]}
        names = [n for n in names if n in wanted]
    return names


def list_demos(path: str | Path, filter_key: str | None = None) -> list[str]:
    """Complete demo group names, sorted numerically (demo_2 before demo_10)."""
    with open_h5(path, "r") as f:
        return _complete_demo_names(f, path, filter_key)


def dataset_info(path: str | Path, camera_map: Mapping[str, str] | None = None) -> dict[str, Any]:
    """File-level facts: ``env_args``, ``total``, ``demos``, ``cameras`` (ours -> file),
    ``mask_entities`` ({our cam: [names]}), ``lengths`` and ``image_size`` (the side of
    the first camera's square frames; None without cameras or for non-square frames)."""
    camera_map = dict(DEFAULT_CAMERA_MAP if camera_map is None else camera_map)
    with open_h5(path, "r") as f:
        names = _complete_demo_names(f, path)
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"]) if "env_args" in data.attrs else None
        info: dict[str, Any] = {
            "env_args": env_args,
            "total": int(data.attrs.get("total", sum(demo_len(data[n]) for n in names))),
            "demos": names,
            "lengths": [demo_len(data[n]) for n in names],
            "cameras": {},
            "mask_entities": {},
            "image_size": None,
        }
        if names:
            obs = data[names[0]].get("obs")
            if obs is not None:
                cams = _cameras_in(obs, camera_map)
                info["cameras"] = cams
                if cams:
                    shape = obs[f"{next(iter(cams.values()))}_image"].shape  # [T, H, W, 3]
                    info["image_size"] = int(shape[1]) if shape[1] == shape[2] else None
                for cam, simcam in cams.items():
                    mk = f"{simcam}_masks"
                    if mk in obs and "entities" in obs[mk].attrs:
                        info["mask_entities"][cam] = json.loads(obs[mk].attrs["entities"])
    return info


def _cameras_in(obs: h5py.Group, camera_map: Mapping[str, str]) -> dict[str, str]:
    """{our cam: simcam} for every ``<simcam>_image`` in ``obs``, in camera_map order first."""
    inverse = {v: k for k, v in camera_map.items()}
    simcams = [k[: -len("_image")] for k in obs.keys() if k.endswith("_image")]
    ordered = [s for s in camera_map.values() if s in simcams] + sorted(
        s for s in simcams if s not in camera_map.values()
    )
    return {inverse.get(s, s): s for s in ordered}


def _read(group: h5py.Group, key: str, path, demo: str) -> np.ndarray:
    if key not in group:
        raise DemoKeyError(path, f"missing dataset {key!r}", key=f"data/{demo}/{key}")
    try:
        return group[key][()]
    except (OSError, RuntimeError) as err:
        raise DemoDataError(path, f"cannot read dataset (corrupt?): {err}", key=f"data/{demo}/{key}") from err


def _check_len(arr: np.ndarray, T: int, path, where: str) -> None:
    if arr.ndim == 0 or arr.shape[0] != T:
        raise DemoDataError(
            path, f"expected {T} steps (num_samples) but the dataset has shape {list(arr.shape)}", key=where
        )


def _read_one(
    f: h5py.File,
    path,
    demo: str,
    cameras: dict[str, str],
    with_masks: bool | Sequence[str],
    obs_keys: Sequence[str | tuple[str, str]],
    camera_map: Mapping[str, str],
    with_state: bool,
) -> TensorDict:
    g = f["data"][demo]
    # with_masks=True: masks of every loaded camera that has them; a list: those, required
    mask_cams = set(with_masks) if isinstance(with_masks, (list, tuple, set)) else set()
    actions = _read(g, "actions", path, demo)
    T = int(g.attrs["num_samples"]) if "num_samples" in g.attrs else int(actions.shape[0])
    if T == 0:
        raise DemoDataError(path, "demo has zero steps", key=f"data/{demo}")
    _check_len(actions, T, path, f"data/{demo}/actions")
    if actions.ndim != 2:
        raise DemoDataError(path, f"expected actions [T, A], got {list(actions.shape)}", key=f"data/{demo}/actions")
    check_finite(actions, path, f"data/{demo}/actions")
    if "obs" not in g:
        raise DemoKeyError(path, "missing group 'obs'", key=f"data/{demo}/obs")
    obs = g["obs"]
    out: dict[str, Any] = {}
    for cam, simcam in cameras.items():
        key = f"{simcam}_image"
        img = _read(obs, key, path, f"{demo}/obs")
        where = f"data/{demo}/obs/{key}"
        if img.dtype != np.uint8 or img.ndim != 4 or img.shape[-1] != 3:
            raise DemoDataError(
                path, f"expected uint8 [T, H, W, 3] images, got {img.dtype} {list(img.shape)}", key=where
            )
        _check_len(img, T, path, where)
        entry = {"pixels": torch.from_numpy(img)}
        mkey = f"{simcam}_masks"
        if cam in mask_cams or (with_masks is True and mkey in obs):
            m = _read(obs, mkey, path, f"{demo}/obs")
            where = f"data/{demo}/obs/{mkey}"
            if m.ndim != 4 or m.shape[2:] != img.shape[1:3]:
                raise DemoDataError(
                    path, f"expected masks [T, M, {img.shape[1]}, {img.shape[2]}], got {list(m.shape)}", key=where
                )
            _check_len(m, T, path, where)
            entry["masks"] = torch.from_numpy(m.astype(np.bool_, copy=False))
        out[cam] = entry

    if PROPRIO_KEY in obs:
        prop = _read(obs, PROPRIO_KEY, path, f"{demo}/obs")
        check_finite(prop, path, f"data/{demo}/obs/{PROPRIO_KEY}")
    else:
        parts = []
        for name, n in ROBOMIMIC_PROPRIO_KEYS:
            if name not in obs:
                raise DemoKeyError(
                    path,
                    f"no proprio: neither obs/{PROPRIO_KEY} nor the robomimic keys "
                    f"{[k for k, _ in ROBOMIMIC_PROPRIO_KEYS]} are all present",
                    key=f"data/{demo}/obs/{name}",
                )
            part = _read(obs, name, path, f"{demo}/obs")
            if part.ndim != 2 or part.shape[1] != n:
                raise DemoDataError(path, f"expected [T, {n}], got {list(part.shape)}", key=f"data/{demo}/obs/{name}")
            check_finite(part, path, f"data/{demo}/obs/{name}")
            parts.append(part)
        prop = np.concatenate(parts, axis=1)
    _check_len(prop, T, path, f"data/{demo}/obs/{PROPRIO_KEY}")
    out["observation"] = torch.from_numpy(prop.astype(np.float32, copy=False).reshape(T, -1))
    out["action"] = torch.from_numpy(actions.astype(np.float32, copy=False))

    if with_state and "states" in g:
        states = _read(g, "states", path, demo)
        _check_len(states, T, path, f"data/{demo}/states")
        check_finite(states, path, f"data/{demo}/states")
        out["state"] = torch.from_numpy(states.astype(np.float64, copy=False).reshape(T, -1))
    if "rewards" in g:
        r = _read(g, "rewards", path, demo)
        _check_len(r, T, path, f"data/{demo}/rewards")
        out["reward"] = torch.from_numpy(r.astype(np.float32).reshape(T, 1))
    else:
        out["reward"] = torch.zeros(T, 1)
    if "dones" in g:
        d = _read(g, "dones", path, demo)
        _check_len(d, T, path, f"data/{demo}/dones")
        out["done"] = torch.from_numpy(d.reshape(T, 1).astype(np.bool_))
    else:
        done = torch.zeros(T, 1, dtype=torch.bool)
        done[-1] = True
        out["done"] = done

    if with_masks is True and not any("masks" in v for k, v in out.items() if k in cameras):
        raise DemoKeyError(
            path, f"with_masks=True but none of the cameras {list(cameras.values())} has "
            f"'<camera>_masks'", key=f"data/{demo}/obs/<camera>_masks",
        )
    for key in obs_keys:
        if isinstance(key, tuple):
            cam, sub = key
            name = f"{camera_map.get(cam, cam)}_{sub}"
        else:
            name = key
        arr = _read(obs, name, path, f"{demo}/obs")
        _check_len(arr, T, path, f"data/{demo}/obs/{name}")
        if isinstance(key, tuple):
            out.setdefault(key[0], {})[key[1]] = torch.from_numpy(arr)
        else:
            out[key] = torch.from_numpy(arr)
    return TensorDict(out, batch_size=[T])


def read_demos(
    path: str | Path,
    num_demos: int | None = None,
    select: str = "first",
    seed: int = 0,
    cameras: Iterable[str] | None = None,
    with_masks: bool | Sequence[str] = False,
    obs_keys: Sequence[str | tuple[str, str]] = (),
    *,
    camera_map: Mapping[str, str] | None = None,
    filter_key: str | None = None,
    with_state: bool = True,
) -> list[TensorDict]:
    """Read demos from a robomimic-layout HDF5 file (ours or robomimic's own).

    Args:
        path: the file.
        num_demos: how many demos; ``None`` = all. More than the file holds raises.
        select: ``"first"`` (first N, numeric demo order) or ``"random"`` (N drawn with
            ``seed``, returned in numeric order). This is where the 15/20/30/50-demo
            settings are chosen.
        cameras: our camera names to load (mapped through ``camera_map``); ``None`` loads
            every ``<simcam>_image`` in the first selected demo.
        with_masks: also load ``(cam, "masks")`` from ``obs/<simcam>_masks``: ``True``
            for every loaded camera that has masks (at least one must), or a list of
            our camera names that must have them.
        obs_keys: extra obs datasets: a string ``k`` reads ``obs/k`` into ``td[k]``;
            a pair ``(cam, x)`` reads ``obs/<simcam>_x`` into ``td[cam, x]``.

    Keyword Args:
        camera_map: ours -> file camera names (default :data:`DEFAULT_CAMERA_MAP`).
        filter_key: restrict to the demos listed in robomimic's ``mask/<filter_key>``.
        with_state: load ``states`` as ``"state"`` when present.

    Returns:
        One TensorDict per demo, batch ``[T]``: ``(cam, "pixels")`` uint8 [T,H,W,3],
        ``(cam, "masks")`` bool [T,M,H,W] (if asked), ``"observation"`` float32 [T,D]
        (``obs/proprio`` or else robot0_eef_pos ‖ robot0_eef_quat ‖ robot0_gripper_qpos),
        ``"action"`` float32 [T,A], ``"state"`` float64 [T,S] (if present),
        ``"reward"`` float32 [T,1], ``"done"`` bool [T,1].

    Raises:
        DemoDataError: unreadable file, wrong shape/dtype, no demos, too few demos.
        DemoKeyError: a needed group or dataset is missing. Both name file and key.
    """
    camera_map = dict(DEFAULT_CAMERA_MAP if camera_map is None else camera_map)
    path = Path(path)
    with open_h5(path, "r") as f:
        names = _complete_demo_names(f, path, filter_key)
        chosen = select_names(names, num_demos, select, seed, path)
        first = f["data"][chosen[0]]
        if cameras is None:
            if "obs" not in first:
                raise DemoKeyError(path, "missing group 'obs'", key=f"data/{chosen[0]}/obs")
            cams = _cameras_in(first["obs"], camera_map)
        else:
            cams = {cam: camera_map.get(cam, cam) for cam in cameras}
        return [
            _read_one(f, path, demo, cams, with_masks, obs_keys, camera_map, with_state)
            for demo in chosen
        ]
