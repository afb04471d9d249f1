"""Demonstration storage (robomimic HDF5, ManiSkill trajectories) and TorchRL replay buffers.

Episode format in memory: a TensorDict with batch ``[T]`` holding ``(cam, "pixels")``
uint8 [T,H,W,3], optional ``(cam, "masks")`` bool [T,M,H,W], ``"observation"`` float32
[T,D], ``"action"`` float32 [T,A], ``"state"`` float64 [T,S], ``"reward"`` [T,1] and
``"done"`` bool [T,1].
"""

from ._common import DemoDataError, DemoFileBusyError, DemoKeyError
from .buffers import (
    EpisodeWindowSampler,
    WindowToChunk,
    concat_episodes,
    make_frame_buffer,
    make_sequence_buffer,
)
from ._hdf5_common import DEFAULT_CAMERA_MAP
from .hdf5_reader import dataset_info, list_demos, read_demos
from .hdf5_writer import DemoWriter
from .maniskill_io import (
    DEFAULT_MANISKILL_CAMERA_MAP,
    read_maniskill_metadata,
    read_maniskill_trajectories,
)

__all__ = [
    "DEFAULT_CAMERA_MAP",
    "DEFAULT_MANISKILL_CAMERA_MAP",
    "DemoDataError",
    "DemoFileBusyError",
    "DemoKeyError",
    "DemoWriter",
    "EpisodeWindowSampler",
    "WindowToChunk",
    "concat_episodes",
    "dataset_info",
    "list_demos",
    "make_frame_buffer",
    "make_sequence_buffer",
    "read_demos",
    "read_maniskill_metadata",
    "read_maniskill_trajectories",
]
