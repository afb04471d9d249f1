"""Demonstration storage (robomimic HDF5, ManiSkill trajectories) and TorchRL replay buffers.

Episode format in memory: a TensorDict with batch ``[T]`` holding ``(cam, "pixels")``
uint8 [T,H,W,3], optional ``(cam, "masks")`` bool [T,M,H,W], ``"observation"`` float32
[T,D], ``"action"`` float32 [T,A], ``"state"`` float64 [T,S], ``"reward"`` [T,1] and
``"done"`` bool [T,1].

The names below load their submodule on first use (:mod:`gap_rl._lazy`).
"""

from gap_rl._lazy import lazy_exports

_OWNERS = {
    "DemoDataError": "_common",
    "DemoFileBusyError": "_common",
    "DemoKeyError": "_common",
    "DEFAULT_CAMERA_MAP": "_hdf5_common",
    "EpisodeWindowSampler": "buffers",
    "WindowToChunk": "buffers",
    "concat_episodes": "buffers",
    "make_frame_buffer": "buffers",
    "make_sequence_buffer": "buffers",
    "dataset_info": "hdf5_reader",
    "list_demos": "hdf5_reader",
    "read_demos": "hdf5_reader",
    "DemoWriter": "hdf5_writer",
    "DEFAULT_MANISKILL_CAMERA_MAP": "maniskill_io",
    "read_maniskill_metadata": "maniskill_io",
    "read_maniskill_trajectories": "maniskill_io",
}
__all__ = sorted(_OWNERS)
__getattr__, __dir__ = lazy_exports(__name__, _OWNERS)
