"""ManiSkill3 trajectory files (``.h5`` + ``.json``) -> this project's episode TensorDicts.

ManiSkill3's recorder writes, per episode, a group ``traj_<k>`` with::

    actions          [T, A]
    terminated, truncated, success, fail   bool [T]      (success/fail when defined)
    rewards          [T]                                  (when recorded)
    env_states/      nested groups, leaves [T+1, ...]     (actors/<name>, articulations/<name>)
    obs/             nested groups, leaves [T+1, ...]     (when recorded with observations)
        agent/qpos, agent/qvel, extra/tcp_pose, ...
        sensor_data/<cam>/rgb           uint8 [T+1, H, W, 3]
        sensor_data/<cam>/segmentation  int   [T+1, H, W, 1]  (per-pixel actor/link ids)

and beside it ``<same name>.json`` with ``env_info`` (``env_id``, ``env_kwargs``,
``max_episode_steps``) and ``episodes`` (``episode_id``, ``elapsed_steps``,
``success``, ``episode_seed``, ``reset_kwargs``, ...).

Time alignment: ManiSkill stores T+1 observations/states for T actions: entry ``i`` is
what was observed *before* action ``i`` and entry ``T`` is the final observation after
the last action. We keep entries ``0 .. T-1`` so that frame ``i`` pairs with
``action[i]`` (the robomimic/our convention) and drop the final one. Files whose obs
already have T entries are taken as they are.

NaN or Inf in the actions, the proprio datasets or the env states (of the entries
kept) is refused with :class:`DemoDataError` naming the file, ``traj_<k>/<dataset>``
and the first bad index.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import h5py
import numpy as np
import torch
from tensordict import TensorDict

from ._common import DemoDataError, DemoKeyError, check_finite, select_names, sort_numbered
from ._hdf5_common import open_h5

__all__ = [
    "DEFAULT_MANISKILL_CAMERA_MAP",
    "read_maniskill_trajectories",
    "read_maniskill_metadata",
]

#: ManiSkill camera name -> our camera name.
DEFAULT_MANISKILL_CAMERA_MAP: dict[str, str] = {"base_camera": "agentview", "hand_camera": "wrist"}
_TRAJ_PREFIX = "traj_"


def read_maniskill_metadata(path: str | Path, json_path: str | Path | None = None) -> dict[str, Any] | None:
    """The ``.json`` beside a trajectory file (``None`` when there is none)."""
    jpath = Path(json_path) if json_path is not None else Path(path).with_suffix(".json")
    if not jpath.exists():
        if json_path is not None:
            raise FileNotFoundError(f"{jpath}: no such ManiSkill metadata file")
        return None
    try:
        return json.loads(jpath.read_text())
    except json.JSONDecodeError as err:
        raise DemoDataError(jpath, f"not valid json: {err}") from err


def _get(group: h5py.Group, key: str, path, where: str) -> np.ndarray:
    if key not in group:
        raise DemoKeyError(path, f"missing dataset {key!r}", key=f"{where}/{key}")
    node = group[key]
    if not isinstance(node, h5py.Dataset):
        raise DemoDataError(path, "expected a dataset, found a group", key=f"{where}/{key}")
    try:
        return node[()]
    except (OSError, RuntimeError) as err:
        raise DemoDataError(path, f"cannot read dataset (corrupt?): {err}", key=f"{where}/{key}") from err


def _align(arr: np.ndarray, T: int, path, where: str) -> np.ndarray:
    if arr.ndim >= 1 and arr.shape[0] == T + 1:
        return arr[:T]
    if arr.ndim >= 1 and arr.shape[0] == T:
        return arr
    raise DemoDataError(path, f"expected T+1={T + 1} (or T) entries, got shape {list(arr.shape)}", key=where)


def _flatten_state(group: h5py.Group, T: int, path, where: str) -> np.ndarray:
    """All leaves of ``env_states`` (sorted by path), flattened per step and concatenated."""
    leaves: list[tuple[str, np.ndarray]] = []

    def visit(name, node):
        if isinstance(node, h5py.Dataset):
            leaves.append((name, node[()]))

    group.visititems(visit)
    if not leaves:
        raise DemoKeyError(path, "env_states has no datasets", key=where)
    parts = []
    for name, arr in sorted(leaves, key=lambda x: x[0]):
        arr = _align(arr, T, path, f"{where}/{name}")
        check_finite(arr, path, f"{where}/{name}")
        parts.append(arr.reshape(T, -1).astype(np.float64))
    return np.concatenate(parts, axis=1)


def _episode_meta(meta: dict | None) -> dict[int, dict]:
    if not meta:
        return {}
    return {int(ep["episode_id"]): ep for ep in meta.get("episodes", []) if "episode_id" in ep}


def read_maniskill_trajectories(
    path: str | Path,
    json_path: str | Path | None = None,
    *,
    num_demos: int | None = None,
    select: str = "first",
    seed: int = 0,
    cameras: Sequence[str] | None = None,
    camera_map: Mapping[str, str] | None = None,
    with_masks: bool = False,
    segmentation_ids: Mapping[str, int | Sequence[int]] | None = None,
    proprio_keys: Sequence[str] = ("agent/qpos", "agent/qvel"),
    only_success: bool = False,
    with_state: bool = True,
) -> list[TensorDict]:
    """Read ManiSkill3 trajectories as episode TensorDicts (batch ``[T]``).

    Args:
        path: the ``.h5`` trajectory file.
        json_path: its metadata; default: same name with ``.json`` (optional).

    Keyword Args:
        num_demos, select, seed: which trajectories (see :func:`gap_rl.data.hdf5.read_demos`),
            applied after ``only_success``; order is numeric ``traj_<k>`` order.
        cameras: our camera names to load; ``None`` = every camera of ``camera_map``
            present under ``obs/sensor_data``.
        camera_map: ManiSkill camera -> ours (default base_camera->agentview,
            hand_camera->wrist); unmapped cameras are skipped unless named in ``cameras``
            by their ManiSkill name.
        with_masks: build ``(cam, "masks")`` bool [T, M, H, W] from
            ``sensor_data/<cam>/segmentation`` with ``segmentation_ids``
            (``{entity: id or [ids]}``, channel order = dict order; ids come from the
            env, e.g. ``actor.per_scene_id``).
        proprio_keys: obs datasets (paths under ``obs/``) flattened and concatenated,
            in order, into ``"observation"`` float32 [T, D]. Match them to the env
            wrapper that produces ``"observation"`` online.
        only_success: keep only trajectories whose json ``success`` (or else the last
            ``success`` flag in the file) is true.
        with_state: ``"state"`` float64 [T, S] = every ``env_states`` leaf, sorted by
            path, flattened and concatenated (actors/... then articulations/...).

    Also returns ``"action"`` float32 [T, A], ``"reward"`` float32 [T, 1] (zeros when
    not recorded) and ``"done"`` bool [T, 1] (terminated | truncated; else last step).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    ms_to_ours = dict(DEFAULT_MANISKILL_CAMERA_MAP if camera_map is None else camera_map)
    ours_to_ms = {v: k for k, v in ms_to_ours.items()}
    if with_masks and not segmentation_ids:
        raise ValueError(
            f"{path}: with_masks=True needs segmentation_ids={{entity: id(s)}} to turn ManiSkill "
            f"segmentation ids into per-entity masks"
        )
    meta = read_maniskill_metadata(path, json_path)
    by_id = _episode_meta(meta)

    with open_h5(path, "r") as f:
        names = sort_numbered(list(f.keys()), _TRAJ_PREFIX)
        if not names:
            raise DemoDataError(path, "no traj_<k> groups: empty or not a ManiSkill trajectory file", key="/")
        if only_success:
            keep = []
            for name in names:
                ep = by_id.get(int(name[len(_TRAJ_PREFIX):]))
                if ep is not None and "success" in ep:
                    ok = bool(ep["success"])
                elif "success" in f[name]:
                    flags = f[name]["success"][()]
                    ok = bool(flags[-1]) if flags.size else False
                else:
                    raise DemoKeyError(
                        path, "only_success=True but neither the json nor the file records success",
                        key=f"{name}/success",
                    )
                if ok:
                    keep.append(name)
            names = keep
        chosen = select_names(names, num_demos, select, seed, path)

        episodes = []
        for name in chosen:
            g = f[name]
            actions = _get(g, "actions", path, name)
            if actions.ndim != 2 or actions.shape[0] == 0:
                raise DemoDataError(path, f"expected actions [T, A] with T > 0, got {list(actions.shape)}",
                                    key=f"{name}/actions")
            check_finite(actions, path, f"{name}/actions")
            T = actions.shape[0]
            out: dict[str, Any] = {"action": torch.from_numpy(actions.astype(np.float32))}

            if cameras is not None or with_masks or proprio_keys:
                if "obs" not in g:
                    raise DemoKeyError(path, "no 'obs' group: record the trajectories with observations",
                                       key=f"{name}/obs")
            obs = g.get("obs")
            sensors = obs.get("sensor_data") if obs is not None else None
            if cameras is None:
                present = list(sensors.keys()) if sensors is not None else []
                cams = {ms_to_ours[c]: c for c in present if c in ms_to_ours}
            else:
                cams = {cam: ours_to_ms.get(cam, cam) for cam in cameras}
            for cam, ms_cam in cams.items():
                where = f"{name}/obs/sensor_data/{ms_cam}"
                if sensors is None or ms_cam not in sensors:
                    raise DemoKeyError(path, f"no camera {ms_cam!r} (for {cam!r})", key=where)
                rgb = _align(_get(sensors[ms_cam], "rgb", path, where), T, path, f"{where}/rgb")
                if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[-1] not in (3, 4):
                    raise DemoDataError(path, f"expected uint8 rgb [T+1, H, W, 3], got {rgb.dtype} "
                                        f"{list(rgb.shape)}", key=f"{where}/rgb")
                entry = {"pixels": torch.from_numpy(np.ascontiguousarray(rgb[..., :3]))}
                if with_masks:
                    seg = _align(_get(sensors[ms_cam], "segmentation", path, where), T, path,
                                 f"{where}/segmentation")
                    if seg.ndim == 4:
                        seg = seg[..., 0]
                    if seg.shape[1:] != rgb.shape[1:3]:
                        raise DemoDataError(path, f"segmentation {list(seg.shape)} does not match rgb "
                                            f"{list(rgb.shape)}", key=f"{where}/segmentation")
                    channels = []
                    for entity, ids in segmentation_ids.items():
                        ids = [ids] if np.isscalar(ids) else list(ids)
                        channels.append(np.isin(seg, ids))
                    entry["masks"] = torch.from_numpy(np.stack(channels, axis=1))
                out[cam] = entry

            if proprio_keys:
                parts = []
                for key in proprio_keys:
                    node_path = f"{name}/obs/{key}"
                    if key not in obs:
                        raise DemoKeyError(path, "missing proprio dataset (see proprio_keys)", key=node_path)
                    arr = _align(_get(obs, key, path, f"{name}/obs"), T, path, node_path)
                    check_finite(arr, path, node_path)
                    parts.append(arr.reshape(T, -1).astype(np.float32))
                out["observation"] = torch.from_numpy(np.concatenate(parts, axis=1))

            if with_state:
                if "env_states" not in g:
                    raise DemoKeyError(path, "missing env_states (pass with_state=False to skip)",
                                       key=f"{name}/env_states")
                out["state"] = torch.from_numpy(_flatten_state(g["env_states"], T, path, f"{name}/env_states"))

            if "rewards" in g:
                r = _get(g, "rewards", path, name)
                out["reward"] = torch.from_numpy(r.reshape(T, 1).astype(np.float32))
            else:
                out["reward"] = torch.zeros(T, 1)
            flags = [g[k][()].reshape(T).astype(bool) for k in ("terminated", "truncated") if k in g]
            if flags:
                done = np.logical_or.reduce(flags)
            else:
                done = np.zeros(T, dtype=bool)
                done[-1] = True
            out["done"] = torch.from_numpy(done.reshape(T, 1))
            if "success" in g:
                out["success"] = torch.from_numpy(g["success"][()].reshape(T, 1).astype(bool))
            episodes.append(TensorDict(out, batch_size=[T]))
    return episodes
