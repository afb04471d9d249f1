"""TorchRL replay buffers over stored demonstrations.

Episodes (TensorDicts with batch ``[T]``, see :mod:`gap_rl.data.hdf5`) are concatenated
into one flat TensorDict of all frames with two index entries,

* ``"episode"`` int64: which episode (0..E-1, in the order given) the frame is from,
* ``"step"``    int64: the frame's time index inside its episode,

and written once into a :class:`~torchrl.data.TensorDictReplayBuffer` over a
:class:`~torchrl.data.LazyMemmapStorage` (memory-mapped files in ``scratch_dir``, a
fresh temporary folder by default, removed at exit). The buffers are read-only
(TorchRL's ``ImmutableDatasetWriter``): ``extend``/``add`` raise, since appending to
a full ring storage would silently overwrite frames and break episode boundaries;
build a new buffer instead. ``"episode"`` also works as
``traj_key`` for TorchRL's own ``SliceSampler`` if someone wants it.

Two constructors:

* :func:`make_sequence_buffer`: windows for Diffusion Policy (obs history + action chunk).
* :func:`make_frame_buffer`: independent random frames (GAP pretraining).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Sequence

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage
from torchrl.data.replay_buffers.writers import ImmutableDatasetWriter

from gap_rl.devices import HOST as HOST_NAME

__all__ = [
    "EPISODE_KEY",
    "STEP_KEY",
    "EpisodeWindowSampler",
    "WindowToChunk",
    "concat_episodes",
    "default_frame_keys",
    "default_sequence_keys",
    "make_frame_buffer",
    "make_sequence_buffer",
]

EPISODE_KEY = "episode"
STEP_KEY = "step"
ACTION_CHUNK_KEY = "action_chunk"
ACTION_PAD_KEY = "action_is_pad"
OBS_PAD_KEY = "obs_is_pad"

_IMAGE_LIKE = ("pixels", "features", "masks")
HOST = torch.device(HOST_NAME)  # where buffers are assembled and indices drawn, whatever the default device
#: a dataset up to this size is stored on the training device: sampling gathers there, no per-step host copy
DEVICE_STORAGE_MAX_BYTES = 4 * 2**30


# --------------------------------------------------------------------------- helpers

def _cam_keys(episode: TensorDictBase, subs: Sequence[str]) -> list[tuple[str, str]]:
    keys = []
    for key in episode.keys():
        value = episode.get(key)
        if isinstance(value, TensorDictBase):
            for sub in subs:
                if sub in value.keys():
                    keys.append((key, sub))
    return keys


def default_sequence_keys(episode: TensorDictBase) -> list[NestedKey]:
    """Policy inputs: every ``(cam, "pixels")`` and ``(cam, "features")``, plus ``"observation"``."""
    keys: list[NestedKey] = list(_cam_keys(episode, ("pixels", "features")))
    if "observation" in episode.keys():
        keys.append("observation")
    return keys


def default_frame_keys(episode: TensorDictBase) -> list[NestedKey]:
    """GAP inputs: every ``(cam, "pixels")``, ``(cam, "features")`` and ``(cam, "masks")``."""
    return list(_cam_keys(episode, _IMAGE_LIKE))


def _check_episodes(episodes: Sequence[TensorDictBase], keys: Sequence[NestedKey]) -> None:
    if len(episodes) == 0:
        raise ValueError("no episodes given")
    for i, ep in enumerate(episodes):
        if ep.batch_dims != 1 or ep.batch_size[0] == 0:
            raise ValueError(f"episode {i}: expected batch_size [T] with T > 0, got {ep.batch_size}")
        present = set(ep.keys(include_nested=True, leaves_only=True))
        for key in keys:
            if key not in present:
                raise KeyError(f"episode {i} has no entry {key!r} (has {sorted(map(str, present))})")


def concat_episodes(
    episodes: Sequence[TensorDictBase], keys: Sequence[NestedKey]
) -> TensorDict:
    """``keys`` of every episode, concatenated along time, plus ``"episode"``/``"step"``."""
    keys = list(keys)
    _check_episodes(episodes, keys)
    parts = []
    for i, ep in enumerate(episodes):
        T = ep.batch_size[0]
        part = ep.select(*keys).to_tensordict() if keys else TensorDict({}, batch_size=[T])
        part.set(EPISODE_KEY, torch.full((T,), i, dtype=torch.int64, device=HOST))
        part.set(STEP_KEY, torch.arange(T, dtype=torch.int64, device=HOST))
        parts.append(part)
    try:
        return torch.cat(parts, 0)
    except Exception as err:  # shape/dtype mismatch between episodes
        raise ValueError(f"episodes disagree on per-step shapes for some of {keys}: {err}") from err


def _make_storage(num_frames: int, scratch_dir: str | Path | None, device: torch.device | None):
    if device is not None:
        return LazyTensorStorage(num_frames, device=device)
    if scratch_dir is None:
        return LazyMemmapStorage(num_frames)
    Path(scratch_dir).mkdir(parents=True, exist_ok=True)
    # a fresh sub-folder, so two buffers never share (and clobber) memmap files
    folder = tempfile.mkdtemp(prefix="gap_rl_rb_", dir=scratch_dir)
    return LazyMemmapStorage(num_frames, scratch_dir=folder, auto_cleanup=True)


def _filled_storage(data: TensorDict, scratch_dir: str | Path | None, device: torch.device | None):
    storage = _make_storage(data.batch_size[0], scratch_dir, device)
    storage.set(torch.arange(data.batch_size[0], device=HOST), data)
    return storage


def _placement(data: TensorDict, device, max_device_bytes: int) -> tuple[torch.device | None, bool]:
    """``(storage device or None for host memmap, pin samples)`` for samples wanted on ``device``."""
    if device is None or torch.device(device).type == "cpu":
        return None, False
    if data.bytes() <= max_device_bytes:
        return torch.device(device), False
    return None, True  # too big for the device: host memmap, samples pinned for an asynchronous copy


def _generator(seed: int | None) -> torch.Generator | None:
    return None if seed is None else torch.Generator(device=HOST).manual_seed(int(seed))


def _on_storage(index: torch.Tensor, storage: Storage) -> torch.Tensor:
    """Host-drawn indices moved to where the storage is (a no-op for host storage)."""
    device = getattr(storage, "device", None)
    return index if device is None or torch.device(device) == HOST else index.to(device, non_blocking=True)


class HostRandomSampler(RandomSampler):
    """TorchRL's uniform sampler, drawing the indices on the host with the buffer's generator
    (TorchRL draws them on the storage's device, which a host generator cannot serve),
    so the same seed gives the same batches wherever the storage is."""

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if len(storage) == 0:
            raise RuntimeError("cannot sample from an empty storage")
        index = torch.randint(0, len(storage), (batch_size,), generator=self._rng, device=HOST)
        return _on_storage(index, storage), {}


# --------------------------------------------------------------------------- sequence buffer

class EpisodeWindowSampler(Sampler):
    """Sample anchor frames ``t`` and return the storage indices of frames ``t-h+1 .. t``.

    Written instead of using :class:`~torchrl.data.SliceSampler` because Diffusion
    Policy's padding differs from what ``SliceSampler`` offers: it pads *before* the
    episode start by repeating the first frame (SliceSampler only pads after the end,
    and only when a whole trajectory is shorter than the slice), it needs a
    different window for observations (``history`` frames ending at ``t``) than for
    actions (``horizon`` steps starting at ``t``), and every frame of every episode
    must be a possible anchor (SliceSampler's ``strict_length`` drops short
    trajectories). Action chunks are precomputed per frame at build time (small), so
    the sampler only has to gather ``history`` frames of the large image entries.

    The anchor is uniform over all frames of all episodes whose padded action steps
    would not exceed ``max_action_pad`` (default ``horizon - 1``: every frame).
    Indices before an episode's first frame are clamped to it. Randomness comes from
    the buffer's generator (``seed`` of :func:`make_sequence_buffer`).

    Returns an index of shape ``[B, history]``.
    """

    requires_shared_state = False

    def __init__(
        self,
        episode_lengths: Sequence[int],
        history: int,
        horizon: int,
        max_action_pad: int | None = None,
    ):
        if history < 1 or horizon < 1:
            raise ValueError(f"history and horizon must be >= 1, got {history}, {horizon}")
        self.history = int(history)
        self.horizon = int(horizon)
        self.max_action_pad = self.horizon - 1 if max_action_pad is None else int(max_action_pad)
        lengths = torch.as_tensor(list(episode_lengths), dtype=torch.int64, device=HOST)
        starts = torch.cumsum(lengths, 0) - lengths
        self.num_frames = int(lengths.sum())
        anchors, first = [], []
        for start, length in zip(starts.tolist(), lengths.tolist()):
            last_anchor = min(length - 1, length - self.horizon + self.max_action_pad)
            if last_anchor < 0:
                continue
            anchors.append(torch.arange(start, start + last_anchor + 1, device=HOST))
            first.append(torch.full((last_anchor + 1,), start, device=HOST))
        if not anchors:
            raise ValueError(
                f"no episode is long enough for horizon={horizon} with max_action_pad={self.max_action_pad}"
            )
        self._anchors = torch.cat(anchors)
        self._first = torch.cat(first)
        self._offsets = torch.arange(-(self.history - 1), 1, device=HOST)

    @property
    def num_anchors(self) -> int:
        return int(self._anchors.numel())

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if len(storage) != self.num_frames:
            raise RuntimeError(
                f"EpisodeWindowSampler was built for {self.num_frames} frames but the storage "
                f"holds {len(storage)}; rebuild the buffer with make_sequence_buffer instead of "
                f"extending it"
            )
        pick = torch.randint(0, self.num_anchors, (batch_size,), generator=self._rng, device=HOST)
        anchor = self._anchors[pick]
        index = anchor[:, None] + self._offsets
        index = torch.maximum(index, self._first[pick][:, None])
        return _on_storage(index, storage), {}

    def _sampleable_count(self, storage: Storage, batch_size: int) -> int:
        return self.num_anchors if len(storage) == self.num_frames else 0

    def _empty(self):
        pass

    def dumps(self, path):
        pass

    def loads(self, path):
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(history={self.history}, horizon={self.horizon}, "
            f"max_action_pad={self.max_action_pad}, anchors={self.num_anchors})"
        )


class WindowToChunk:
    """Buffer transform: ``[B, history]`` gathered frames -> one sample per anchor.

    Output batch ``[B]``: each obs key ``[B, history, ...]``, ``"action"``
    ``[B, horizon, A]``, ``"action_is_pad"`` ``[B, horizon]``, ``"obs_is_pad"``
    ``[B, history]``, ``"episode"`` and ``"step"`` (of the anchor frame t) ``[B]``.
    """

    def __init__(self, obs_keys: Sequence[NestedKey], history: int):
        self.obs_keys = list(obs_keys)
        self.history = int(history)

    def __call__(self, td: TensorDictBase) -> TensorDict:
        B = td.batch_size[0]
        out = TensorDict({}, batch_size=[B])
        for key in self.obs_keys:
            out.set(key, td.get(key))
        last = td[:, -1]
        out.set("action", last.get(ACTION_CHUNK_KEY))
        out.set(ACTION_PAD_KEY, last.get(ACTION_PAD_KEY))
        step = last.get(STEP_KEY)
        offsets = torch.arange(-(self.history - 1), 1, device=step.device)
        out.set(OBS_PAD_KEY, (step[:, None] + offsets) < 0)
        out.set(EPISODE_KEY, last.get(EPISODE_KEY))
        out.set(STEP_KEY, step)
        return out


def _action_chunks(action: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    T = action.shape[0]
    idx = torch.arange(T, device=action.device)[:, None] + torch.arange(horizon, device=action.device)
    pad = idx > T - 1
    return action[idx.clamp_max(T - 1)], pad


def make_sequence_buffer(
    episodes: Sequence[TensorDictBase],
    *,
    history: int = 2,
    horizon: int = 16,
    batch_size: int = 64,
    keys: Sequence[NestedKey] | None = None,
    seed: int | None = None,
    scratch_dir: str | Path | None = None,
    max_action_pad: int | None = None,
    action_key: NestedKey = "action",
    device: torch.device | str | None = None,
    max_device_bytes: int = DEVICE_STORAGE_MAX_BYTES,
) -> TensorDictReplayBuffer:
    """Replay buffer of Diffusion Policy training windows.

    For an anchor frame ``t`` (uniform over every frame of every episode), one sample is

    ======================== ======================= ==================================
    key                      shape                   content
    ======================== ======================= ==================================
    each of ``keys``         ``[B, history, ...]``   frames ``t-history+1 .. t``; before
                                                     the episode start the first frame
                                                     is repeated
    ``"action"``             ``[B, horizon, A]``     ``a_t .. a_{t+horizon-1}``; past the
                                                     end the last action is repeated
    ``"action_is_pad"``      bool ``[B, horizon]``   True where the action was padded
    ``"obs_is_pad"``         bool ``[B, history]``   True where the frame was padded
    ``"episode"``/``"step"`` int64 ``[B]``           episode id and t of the anchor
    ``"index"``              int64 ``[B, history]``  storage indices (added by TorchRL)
    ======================== ======================= ==================================

    (images stay as stored: uint8 ``[H, W, 3]`` per frame.)

    Args:
        episodes: TensorDicts with batch ``[T]``.
        history: observation frames per sample (2 = frames t-1, t).
        horizon: actions per chunk.
        batch_size: samples per :meth:`sample` call.
        keys: observation entries to keep; default :func:`default_sequence_keys`
            (``(cam, "pixels")``, ``(cam, "features")``, ``"observation"``).
        seed: seeds the buffer's own ``torch.Generator``: same episodes + same seed
            = same sequence of batches. ``None`` uses torch's global RNG.
        scratch_dir: parent folder for the memmap files (a fresh sub-folder is made).
        max_action_pad: at most this many padded actions per chunk (default
            ``horizon - 1``: every frame can be an anchor; Diffusion Policy's
            ``pad_after = n_action_steps - 1`` corresponds to e.g. 7).
        action_key: where the per-step action is in the episodes.
        device: where training reads the samples. On a CUDA device, data of at most
            ``max_device_bytes`` is stored there (samples are gathered on the device);
            larger data stays memory-mapped on the host and samples come out in pinned
            memory, ready for an asynchronous copy. ``None`` or the CPU: host memmap.
            The indices are drawn on the host either way, so a seed gives the same
            batches on every device.

    The buffer is read-only (``extend`` raises); build a new one for other episodes.
    """
    if not len(episodes):
        raise ValueError("no episodes given")
    keys = default_sequence_keys(episodes[0]) if keys is None else list(keys)
    _check_episodes(episodes, list(keys) + [action_key])
    flat_parts = []
    for ep in episodes:
        chunk, pad = _action_chunks(ep.get(action_key), horizon)
        part = ep.select(*keys).to_tensordict()
        part.set(ACTION_CHUNK_KEY, chunk)
        part.set(ACTION_PAD_KEY, pad)
        flat_parts.append(part)
    data = concat_episodes(flat_parts, list(keys) + [ACTION_CHUNK_KEY, ACTION_PAD_KEY])
    sampler = EpisodeWindowSampler(
        [ep.batch_size[0] for ep in episodes], history, horizon, max_action_pad
    )
    storage_device, pin = _placement(data, device, max_device_bytes)
    rb = TensorDictReplayBuffer(
        storage=_filled_storage(data, scratch_dir, storage_device),
        writer=ImmutableDatasetWriter(),
        sampler=sampler,
        batch_size=batch_size,
        transform=WindowToChunk(keys, history),
        generator=_generator(seed),
        pin_memory=pin,
    )
    return rb


# --------------------------------------------------------------------------- frame buffer

def make_frame_buffer(
    episodes: Sequence[TensorDictBase],
    *,
    keys: Sequence[NestedKey] | None = None,
    batch_size: int = 64,
    seed: int | None = None,
    scratch_dir: str | Path | None = None,
    device: torch.device | str | None = None,
    max_device_bytes: int = DEVICE_STORAGE_MAX_BYTES,
) -> TensorDictReplayBuffer:
    """Replay buffer of independent frames (uniform, with replacement) for GAP pretraining.

    Samples have batch ``[B]`` with each of ``keys`` per frame (default
    :func:`default_frame_keys`: ``(cam, "pixels"|"features"|"masks")``), plus
    ``"episode"``, ``"step"`` and TorchRL's ``"index"``. ``seed`` seeds the buffer's own
    generator (reproducible); ``None`` uses the global RNG. ``device`` /
    ``max_device_bytes``: where samples are wanted, as for :func:`make_sequence_buffer`.
    """
    if keys is None:
        if not len(episodes):
            raise ValueError("no episodes given")
        keys = default_frame_keys(episodes[0])
        if not keys:
            raise KeyError("episodes have no (cam, 'pixels'|'features'|'masks') entries; pass keys=")
    data = concat_episodes(episodes, list(keys))
    storage_device, pin = _placement(data, device, max_device_bytes)
    rb = TensorDictReplayBuffer(
        storage=_filled_storage(data, scratch_dir, storage_device),
        writer=ImmutableDatasetWriter(),
        sampler=HostRandomSampler(),
        batch_size=batch_size,
        generator=_generator(seed),
        pin_memory=pin,
    )
    return rb
