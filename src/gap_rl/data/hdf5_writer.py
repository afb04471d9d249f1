"""Writing demonstrations in the robomimic HDF5 layout (see :mod:`gap_rl.data.hdf5`).

Crash safety. Each demo is written in full, the file is flushed, and only then is the
demo's ``num_samples`` attribute set and the file flushed again. A demo group in a
gap_rl file without ``num_samples`` is therefore a partial write: :class:`DemoWriter`
deletes it when it reopens the file (so a rerun appends from the same index) and
:func:`gap_rl.data.hdf5_reader.read_demos` skips it with a warning.
``data.attrs["total"]`` is recomputed from the complete demos on every open and after
every append. Ctrl-C arriving during an append is held back until the demo is complete
(:mod:`gap_rl.data._interrupts`). A hard kill (SIGKILL, power loss) in the middle of
HDF5 metadata writes can still, rarely, leave a file HDF5 cannot open; that is a limit
of HDF5 without journaling, and the reader reports it as :class:`DemoDataError`
naming the file.

An episode with NaN or Inf in its actions, observations or states is refused before
anything is written.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import h5py
import numpy as np
import torch
from tensordict import TensorDictBase

from ._common import DemoDataError, check_finite, sort_numbered
from ._hdf5_common import (
    DEFAULT_CAMERA_MAP,
    DEMO_PREFIX,
    FORMAT_VERSION,
    PROPRIO_KEY,
    ROBOMIMIC_PROPRIO_KEYS,
    demo_len,
    is_complete,
    open_h5,
)
from ._interrupts import hold_interrupts

__all__ = ["DemoWriter"]

# top-level episode entries that are not observations and are not stored under obs/
_NOT_OBS = {"next", "collector", "done", "terminated", "truncated", "is_init", "reward",
            "action", "state", "observation", "episode", "step", "index"}


def _np(value: torch.Tensor) -> np.ndarray:
    return value.detach().cpu().numpy()


def _env_args_equal(a: Any, b: Any) -> bool:
    return json.loads(json.dumps(a, sort_keys=True, default=str)) == json.loads(
        json.dumps(b, sort_keys=True, default=str)
    )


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
        self._file = open_h5(self.path, "a")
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
        return sort_numbered(list(self._data.keys()), DEMO_PREFIX)

    def __len__(self) -> int:
        return len(self.demo_names)

    @property
    def total(self) -> int:
        return int(self._data.attrs["total"])

    @property
    def next_index(self) -> int:
        names = self.demo_names
        return int(names[-1][len(DEMO_PREFIX):]) + 1 if names else 0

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
        for name in sort_numbered(list(self._data.keys()), DEMO_PREFIX):
            if not is_complete(self._data[name], True):
                del self._data[name]
                removed.append(name)
        if removed:
            warnings.warn(
                f"{self.path}: removed partial demo group(s) {removed} left by an interrupted write",
                stacklevel=3,
            )
        return removed

    def _update_total(self) -> None:
        self._data.attrs["total"] = int(sum(demo_len(self._data[n]) for n in self.demo_names))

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
        self._check_finite(obs, "observation")
        out[f"obs/{PROPRIO_KEY}"] = (obs, {})
        if obs.shape[1] == sum(n for _, n in ROBOMIMIC_PROPRIO_KEYS):
            start = 0
            for name, n in ROBOMIMIC_PROPRIO_KEYS:
                out[f"obs/{name}"] = (obs[:, start:start + n], {})
                start += n
        act = _np(episode.get("action")).astype(np.float32, copy=False)
        if act.ndim != 2:
            raise ValueError(f"{self.path}: 'action' must be [T, A], got {list(act.shape)}")
        self._check_finite(act, "action")
        out["actions"] = (act, {})
        if "state" in episode.keys():
            states = _np(episode.get("state")).astype(np.float64, copy=False).reshape(T, -1)
            self._check_finite(states, "state")
            out["states"] = (states, {})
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

    def _check_finite(self, array: np.ndarray, entry: str) -> None:
        check_finite(array, self.path, key=entry,
                     what=f"the episode given to append (nothing written; it would have been "
                     f"data/{DEMO_PREFIX}{self.next_index})")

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

        Raises:
            ValueError: an entry has the wrong dtype or shape (nothing is written).
            DemoDataError: NaN or Inf in ``"action"``, ``"observation"`` or ``"state"``
                (the entry and the first bad index are named), or per-step shapes that
                differ from the demos already in the file. Nothing is written.
        """
        datasets = self._datasets(episode)
        self._check_against_existing(datasets)
        T = episode.batch_size[0]
        name = f"{DEMO_PREFIX}{self.next_index}"
        with hold_interrupts():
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
