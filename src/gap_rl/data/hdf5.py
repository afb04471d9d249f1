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

Writer and reader are separate modules: :mod:`gap_rl.data.hdf5_writer`
(:class:`DemoWriter`: crash safety, Ctrl-C, NaN/Inf refused) and
:mod:`gap_rl.data.hdf5_reader` (:func:`read_demos`, :func:`list_demos`,
:func:`dataset_info`); the names they share are in :mod:`gap_rl.data._hdf5_common`.
This module re-exports them, so ``from gap_rl.data.hdf5 import DemoWriter, read_demos``
keeps working.
"""

from ._hdf5_common import (
    DEFAULT_CAMERA_MAP,
    DEMO_PREFIX,
    FORMAT_VERSION,
    PROPRIO_KEY,
    ROBOMIMIC_PROPRIO_KEYS,
)
from ._hdf5_common import open_h5 as _open  # noqa: F401 - old private name, kept for callers
from .hdf5_reader import _cameras_in, _read_one  # noqa: F401 - idem (gap_rl.viz used them)
from .hdf5_reader import dataset_info, list_demos, read_demos
from .hdf5_writer import DemoWriter

__all__ = [
    "DEFAULT_CAMERA_MAP",
    "DEMO_PREFIX",
    "FORMAT_VERSION",
    "PROPRIO_KEY",
    "ROBOMIMIC_PROPRIO_KEYS",
    "DemoWriter",
    "dataset_info",
    "list_demos",
    "read_demos",
]
