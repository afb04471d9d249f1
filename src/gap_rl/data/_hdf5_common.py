"""What the robomimic-layout writer and reader share: names in the file, opening it,
and telling a complete demo from a partial one. The layout is in :mod:`gap_rl.data.hdf5`."""

from __future__ import annotations

import h5py

from ._common import DemoDataError, DemoFileBusyError

__all__ = [
    "DEFAULT_CAMERA_MAP",
    "DEMO_PREFIX",
    "FORMAT_VERSION",
    "PROPRIO_KEY",
    "ROBOMIMIC_PROPRIO_KEYS",
    "demo_len",
    "is_complete",
    "open_h5",
]

#: our camera name -> robomimic / simulator camera name in the file.
DEFAULT_CAMERA_MAP: dict[str, str] = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}
#: obs key under which the full proprio vector ("observation") is stored.
PROPRIO_KEY = "proprio"
#: robomimic proprio keys, in the order they make up a 9-D "observation".
ROBOMIMIC_PROPRIO_KEYS: tuple[tuple[str, int], ...] = (
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_gripper_qpos", 2),
)
#: ``data.attrs["gap_rl_format"]`` of the files this project writes.
FORMAT_VERSION = 1
DEMO_PREFIX = "demo_"


def open_h5(path, mode: str) -> h5py.File:
    """``h5py.File(path, mode)`` with the errors named: a file to read that is not there is
    ``FileNotFoundError``, a lock held by a writer in another process :class:`DemoFileBusyError`,
    anything else unreadable :class:`DemoDataError`."""
    try:
        return h5py.File(path, mode)
    except FileNotFoundError as err:
        if mode == "r":
            raise FileNotFoundError(f"{path}: no such demo file") from None
        raise FileNotFoundError(f"{path}: cannot create it with mode {mode!r}: {err}") from err
    except OSError as err:  # truncated, not HDF5, locked...
        if "unable to lock file" in str(err) or getattr(err, "errno", None) in (11, 35):
            raise DemoFileBusyError(
                path, f"is open for writing in another process (HDF5 file lock held), cannot open it "
                f"with mode {mode!r}; wait for that process to finish: {err}") from err
        raise DemoDataError(path, f"cannot open as HDF5 (truncated or corrupt file?): {err}") from err


def is_complete(group: h5py.Group, gap_rl_file: bool) -> bool:
    """A demo group is complete once ``num_samples`` is set (in files this project wrote;
    other files' demos are taken as complete)."""
    return (not gap_rl_file) or ("num_samples" in group.attrs)


def demo_len(group: h5py.Group) -> int:
    if "num_samples" in group.attrs:
        return int(group.attrs["num_samples"])
    if "actions" in group:
        return int(group["actions"].shape[0])
    return 0
