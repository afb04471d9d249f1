"""Demonstrations in the robomimic HDF5 layout.

File layout written by :class:`DemoWriter` (and read by :func:`read_demos`)::

    data/                         attrs: env_args (json str), total (sum of num_samples),
                                         gap_rl_format (int, only in files this module made)
        demo_<k>/                 attrs: num_samples (written LAST: marks the demo complete),
                                         plus whatever the caller passed (seed, try index...)
            obs/<simcam>_image    uint8 [T, H, W, 3]      from (cam, "pixels")
            obs/<simcam>_masks    bool  [T, M, H, W]      from (cam, "masks"); attr
                                                          ``entities`` = json list of names
            obs/<simcam>_<x>      [T, ...]                any other (cam, x) entry
            obs/proprio           float32 [T, D]          the full "observation" vector
            obs/robot0_eef_pos    [T, 3]  \\
            obs/robot0_eef_quat   [T, 4]   > only when D == 9 (robomimic split of
            obs/robot0_gripper_qpos [T, 2]/  the same vector: pos, quat, gripper)
            obs/<name>            any other top-level per-step array
            actions               float32 [T, A]
            states                float64 [T, S]          (when the episode has "state")
            rewards               float64 [T]
            dones                 int64   [T]

``camera_map`` maps this project's camera names to robomimic/simulator names
(default ``{"agentview": "agentview", "wrist": "robot0_eye_in_hand"}``); a camera not in
the map keeps its own name. ``next_obs`` is not written (this project never reads it).

Crash safety. Each demo is written in full, the file is flushed, and only then is the
demo's ``num_samples`` attribute set and the file flushed again. A demo group in a
gap_rl file without ``num_samples`` is therefore a partial write: :class:`DemoWriter`
deletes it when it reopens the file (so a rerun appends from the same index) and
:func:`read_demos` skips it with a warning. ``data.attrs["total"]`` is recomputed from
the complete demos on every open and after every append. Ctrl-C arriving during an
append is held back until the demo is complete. A hard kill (SIGKILL, power loss)
in the middle of HDF5 metadata writes can still, rarely, leave a file HDF5 cannot
open; that is a limit of HDF5 without journaling, and :func:`read_demos` reports it
as :class:`DemoDataError` naming the file.
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import warnings
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import h5py
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from ._common import DemoDataError, DemoFileBusyError, DemoKeyError, select_names, sort_numbered

__all__ = [
    "DEFAULT_CAMERA_MAP",
    "PROPRIO_KEY",
    "ROBOMIMIC_PROPRIO_KEYS",
    "DemoWriter",
    "read_demos",
    "list_demos",
    "dataset_info",
]

DEFAULT_CAMERA_MAP: dict[str, str] = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}
#: obs key under which the full proprio vector ("observation") is stored.
PROPRIO_KEY = "proprio"
#: robomimic proprio keys, in the order they make up a 9-D "observation".
ROBOMIMIC_PROPRIO_KEYS: tuple[tuple[str, int], ...] = (
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_gripper_qpos", 2),
)
FORMAT_VERSION = 1
_DEMO_PREFIX = "demo_"
# top-level episode entries that are not observations and are not stored under obs/
_NOT_OBS = {"next", "collector", "done", "terminated", "truncated", "is_init", "reward",
            "action", "state", "observation", "episode", "step", "index"}


# --------------------------------------------------------------------------- helpers

def _open(path, mode: str) -> h5py.File:
    try:
        return h5py.File(path, mode)
    except FileNotFoundError:
        raise
    except OSError as err:  # truncated, not HDF5, locked...
        if "unable to lock file" in str(err) or getattr(err, "errno", None) in (11, 35):
            raise DemoFileBusyError(
                path, f"is open for writing in another process (HDF5 file lock held), cannot open it "
                f"with mode {mode!r}; wait for that process to finish: {err}") from err
        raise DemoDataError(path, f"cannot open as HDF5 (truncated or corrupt file?): {err}") from err


def _is_complete(group: h5py.Group, gap_rl_file: bool) -> bool:
    return (not gap_rl_file) or ("num_samples" in group.attrs)


def _demo_len(group: h5py.Group) -> int:
    if "num_samples" in group.attrs:
        return int(group.attrs["num_samples"])
    if "actions" in group:
        return int(group["actions"].shape[0])
    return 0


@contextlib.contextmanager
def _hold_interrupts():
    """Delay SIGINT until the block is done (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []

    def _remember(signum, frame):
        pending.append(signum)

    try:
        previous = signal.signal(signal.SIGINT, _remember)
    except (ValueError, OSError):  # e.g. embedded interpreters
        yield
        return
    try:
        yield
    finally:
        # None: the old handler was not installed from Python; the default is the closest
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
        if pending and previous is not signal.SIG_IGN:
            if callable(previous):
                previous(signal.SIGINT, None)
            else:
                raise KeyboardInterrupt


def _np(value: torch.Tensor) -> np.ndarray:
    return value.detach().cpu().numpy()


def _env_args_equal(a: Any, b: Any) -> bool:
    return json.loads(json.dumps(a, sort_keys=True, default=str)) == json.loads(
        json.dumps(b, sort_keys=True, default=str)
    )


# --------------------------------------------------------------------------- writer

class DemoWriter:
    """Append episodes to a robomimic-layout HDF5 file, safely and resumably.

    Args:
        path: the ``.hdf5`` file; created (with parent folders) if missing, appended to
            otherwise (next demo index = largest complete index + 1).
        env_args: stored as json in ``data.attrs["env_args"]``. When the file already has
            ``env_args`` they must be equal, so one file never mixes configurations.
        camera_map: our camera name -> robomimic camera name.

    Keyword Args:
        entities: names of the mask channels, either one list for every camera or a
            ``{cam: [names]}`` dict; stored as the ``entities`` attribute of each
            ``obs/<simcam>_masks`` dataset.
        compression: h5py compression for image and mask datasets (e.g. ``"gzip"``,
            ``"lzf"``); ``None`` (default) stores them raw, as robomimic does.

    Use as a context manager or call :meth:`close`. ``removed`` lists the partial demo
    groups that were deleted on open.
    """

    def __init__(
        self,
        path: str | Path,
        env_args: Mapping[str, Any],
        camera_map: Mapping[str, str] | None = None,
        *,
        entities: Sequence[str] | Mapping[str, Sequence[str]] | None = None,
        compression: str | None = None,
    ):
        self.path = Path(path)
        self.camera_map = dict(DEFAULT_CAMERA_MAP if camera_map is None else camera_map)
        self.entities = entities
        self.compression = compression
        self.path.parent.mkdir(parents=True, exist_ok=True)
        existed = self.path.exists() and self.path.stat().st_size > 0
        self._file = _open(self.path, "a")
        try:
            self._data = self._file.require_group("data")
            if not existed:
                self._data.attrs["gap_rl_format"] = FORMAT_VERSION
            self.removed = self._remove_partial()
            if "env_args" in self._data.attrs:
                stored = json.loads(self._data.attrs["env_args"])
                if not _env_args_equal(stored, env_args):
                    raise DemoDataError(
                        self.path,
                        f"env_args differ from those already in the file: file has {stored}, "
                        f"writer was given {dict(env_args)}; write to another file",
                        key="data.attrs[env_args]",
                    )
            else:
                self._data.attrs["env_args"] = json.dumps(dict(env_args), default=str)
            self._update_total()
            self._file.flush()
        except BaseException:
            self._file.close()
            raise

    # -- state
    @property
    def gap_rl_file(self) -> bool:
        return "gap_rl_format" in self._data.attrs

    @property
    def demo_names(self) -> list[str]:
        return sort_numbered(list(self._data.keys()), _DEMO_PREFIX)

    def __len__(self) -> int:
        return len(self.demo_names)

    @property
    def total(self) -> int:
        return int(self._data.attrs["total"])

    @property
    def next_index(self) -> int:
        names = self.demo_names
        return int(names[-1][len(_DEMO_PREFIX):]) + 1 if names else 0

    def demo_attrs(self, name: str) -> dict[str, Any]:
        return {k: (v.item() if hasattr(v, "item") else v) for k, v in self._data[name].attrs.items()}

    def get_meta(self, key: str, default: Any = None) -> Any:
        """A ``data`` attribute, numpy scalars turned into Python ones."""
        if key not in self._data.attrs:
            return default
        value = self._data.attrs[key]
        return value.item() if hasattr(value, "item") else value

    def set_meta(self, key: str, value: Any) -> None:
        """Set a ``data`` attribute and flush (used by collection to record tries)."""
        self._data.attrs[key] = value
        self._file.flush()

    def _remove_partial(self) -> list[str]:
        removed = []
        if not self.gap_rl_file:
            return removed
        for name in sort_numbered(list(self._data.keys()), _DEMO_PREFIX):
            if not _is_complete(self._data[name], True):
                del self._data[name]
                removed.append(name)
        if removed:
            warnings.warn(
                f"{self.path}: removed partial demo group(s) {removed} left by an interrupted write",
                stacklevel=3,
            )
        return removed

    def _update_total(self) -> None:
        self._data.attrs["total"] = int(sum(_demo_len(self._data[n]) for n in self.demo_names))

    # -- writing
    def _entities_for(self, cam: str) -> list[str] | None:
        if self.entities is None:
            return None
        if isinstance(self.entities, Mapping):
            names = self.entities.get(cam)
            return None if names is None else list(names)
        return list(self.entities)

    def _datasets(self, episode: TensorDictBase) -> dict[str, tuple[np.ndarray, dict]]:
        """Flatten an episode to ``{hdf5 path: (array, attrs)}``, validating as it goes."""
        if episode.batch_dims != 1:
            raise ValueError(f"{self.path}: episode must have batch_size [T], got {episode.batch_size}")
        T = episode.batch_size[0]
        if T == 0:
            raise ValueError(f"{self.path}: cannot write an empty episode (T == 0)")
        out: dict[str, tuple[np.ndarray, dict]] = {}
        for required in ("action", "observation"):
            if required not in episode.keys():
                raise KeyError(f"{self.path}: episode has no {required!r} entry")
        for key in episode.keys():
            value = episode.get(key)
            if isinstance(value, TensorDictBase):
                if key in _NOT_OBS:
                    continue
                if "pixels" not in value.keys() and "masks" not in value.keys() and key not in self.camera_map:
                    # a nested non-camera group: flatten its leaves with "_"
                    for sub, leaf in value.items(include_nested=True, leaves_only=True):
                        sub = sub if isinstance(sub, tuple) else (sub,)
                        out[f"obs/{key}_{'_'.join(sub)}"] = (_np(leaf), {})
                    continue
                simcam = self.camera_map.get(key, key)
                for sub, leaf in value.items(include_nested=True, leaves_only=True):
                    sub = sub if isinstance(sub, tuple) else (sub,)
                    arr = _np(leaf)
                    if sub == ("pixels",):
                        if arr.dtype != np.uint8 or arr.ndim != 4 or arr.shape[-1] != 3:
                            raise ValueError(
                                f"{self.path}: ({key!r}, 'pixels') must be uint8 [T, H, W, 3], "
                                f"got {arr.dtype} {list(arr.shape)}"
                            )
                        out[f"obs/{simcam}_image"] = (arr, {})
                    elif sub == ("masks",):
                        if arr.dtype != np.bool_ or arr.ndim != 4:
                            raise ValueError(
                                f"{self.path}: ({key!r}, 'masks') must be bool [T, M, H, W], "
                                f"got {arr.dtype} {list(arr.shape)}"
                            )
                        attrs = {}
                        names = self._entities_for(key)
                        if names is not None:
                            if len(names) != arr.shape[1]:
                                raise ValueError(
                                    f"{self.path}: ({key!r}, 'masks') has {arr.shape[1]} channels "
                                    f"but {len(names)} entity names were given: {names}"
                                )
                            attrs["entities"] = json.dumps(names)
                        out[f"obs/{simcam}_masks"] = (arr, attrs)
                    else:
                        out[f"obs/{simcam}_{'_'.join(sub)}"] = (arr, {})
                continue
            if key in _NOT_OBS or not isinstance(value, torch.Tensor):
                continue
            out[f"obs/{key}"] = (_np(value), {})

        obs = _np(episode.get("observation")).astype(np.float32, copy=False)
        if obs.ndim != 2:
            raise ValueError(f"{self.path}: 'observation' must be [T, D], got {list(obs.shape)}")
        out[f"obs/{PROPRIO_KEY}"] = (obs, {})
        if obs.shape[1] == sum(n for _, n in ROBOMIMIC_PROPRIO_KEYS):
            start = 0
            for name, n in ROBOMIMIC_PROPRIO_KEYS:
                out[f"obs/{name}"] = (obs[:, start:start + n], {})
                start += n
        act = _np(episode.get("action")).astype(np.float32, copy=False)
        if act.ndim != 2:
            raise ValueError(f"{self.path}: 'action' must be [T, A], got {list(act.shape)}")
        out["actions"] = (act, {})
        if "state" in episode.keys():
            out["states"] = (_np(episode.get("state")).astype(np.float64, copy=False).reshape(T, -1), {})
        # TorchRL rollouts keep the outcome of step t under "next" (the root "done" is
        # the flag of the observation at t, False all along); stored episodes at the root.
        nested = set(episode.keys(include_nested=True))
        reward = episode.get(("next", "reward")) if ("next", "reward") in nested else episode.get("reward", None)
        reward = np.zeros(T) if reward is None else _np(reward).reshape(T).astype(np.float64)
        out["rewards"] = (reward, {})
        done = episode.get(("next", "done")) if ("next", "done") in nested else episode.get("done", None)
        if done is None:
            done = np.zeros(T, dtype=np.int64)
            done[-1] = 1
        else:
            done = _np(done).reshape(T).astype(np.int64)
        out["dones"] = (done, {})
        return out

    def _check_against_existing(self, datasets: dict[str, tuple[np.ndarray, dict]]) -> None:
        names = self.demo_names
        if not names:
            return
        ref = self._data[names[0]]
        for key, (arr, _) in datasets.items():
            if key in ref and isinstance(ref[key], h5py.Dataset):
                shape = tuple(ref[key].shape[1:])
                if shape != tuple(arr.shape[1:]):
                    raise DemoDataError(
                        self.path,
                        f"new demo has per-step shape {list(arr.shape[1:])} but {names[0]} has "
                        f"{list(shape)}; a file must hold one configuration",
                        key=key,
                    )

    def append(self, episode: TensorDictBase, **attrs: Any) -> str:
        """Write one episode as the next ``demo_<k>``; returns the group name.

        Extra keyword arguments become attributes of the demo group (e.g. ``seed=12``).
        """
        datasets = self._datasets(episode)
        self._check_against_existing(datasets)
        T = episode.batch_size[0]
        name = f"{_DEMO_PREFIX}{self.next_index}"
        with _hold_interrupts():
            group = self._data.create_group(name)
            try:
                for key, (arr, ds_attrs) in datasets.items():
                    big = key.endswith("_image") or key.endswith("_masks")
                    ds = group.create_dataset(
                        key, data=np.ascontiguousarray(arr),
                        compression=self.compression if big else None,
                    )
                    for k, v in ds_attrs.items():
                        ds.attrs[k] = v
                for k, v in attrs.items():
                    group.attrs[k] = v
                self._file.flush()
                group.attrs["num_samples"] = int(T)  # completion marker, written last
                self._update_total()
                self._file.flush()
            except Exception:
                # a Python-level failure mid-write: drop the partial group right away
                if name in self._data:
                    del self._data[name]
                    self._file.flush()
                raise
        return name

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if self._file.id.valid:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> "DemoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------- reader

def _complete_demo_names(f: h5py.File, path, filter_key: str | None = None) -> list[str]:
    if "data" not in f:
        raise DemoKeyError(path, "no 'data' group: not a robomimic-layout demo file (or empty)", key="data")
    data = f["data"]
    gap_rl_file = "gap_rl_format" in data.attrs
    names = sort_numbered(list(data.keys()), _DEMO_PREFIX)
    partial = [n for n in names if not _is_complete(data[n], gap_rl_file)]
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
    with _open(path, "r") as f:
        return _complete_demo_names(f, path, filter_key)


def dataset_info(path: str | Path, camera_map: Mapping[str, str] | None = None) -> dict[str, Any]:
    """File-level facts: ``env_args``, ``total``, ``demos``, ``cameras`` (ours -> file),
    ``mask_entities`` ({our cam: [names]}) and ``lengths``."""
    camera_map = dict(DEFAULT_CAMERA_MAP if camera_map is None else camera_map)
    with _open(path, "r") as f:
        names = _complete_demo_names(f, path)
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"]) if "env_args" in data.attrs else None
        info: dict[str, Any] = {
            "env_args": env_args,
            "total": int(data.attrs.get("total", sum(_demo_len(data[n]) for n in names))),
            "demos": names,
            "lengths": [_demo_len(data[n]) for n in names],
            "cameras": {},
            "mask_entities": {},
        }
        if names:
            obs = data[names[0]].get("obs")
            if obs is not None:
                cams = _cameras_in(obs, camera_map)
                info["cameras"] = cams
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
            parts.append(part)
        prop = np.concatenate(parts, axis=1)
    _check_len(prop, T, path, f"data/{demo}/obs/{PROPRIO_KEY}")
    out["observation"] = torch.from_numpy(prop.astype(np.float32, copy=False).reshape(T, -1))
    out["action"] = torch.from_numpy(actions.astype(np.float32, copy=False))

    if with_state and "states" in g:
        states = _read(g, "states", path, demo)
        _check_len(states, T, path, f"data/{demo}/states")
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
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such demo file")
    with _open(path, "r") as f:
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
