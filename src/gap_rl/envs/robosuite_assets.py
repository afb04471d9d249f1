"""Which of robosuite's mesh and texture files our robosuite tasks load.

robosuite's wheel carries every robot's meshes (about 550 MB unpacked); the Panda tasks
here load about 50 MB of them. A machine that can only receive a small bundle (the lent
GPU machine: 64 MiB in all, no package index) gets a robosuite with the unused meshes and
textures left out. What a task loads is read off the model it compiles: robosuite writes
every mesh, texture and height-field file into the merged MJCF with its absolute path.
XML, JSON and Python files are small and always kept, so only files with one of
:data:`BINARY_ASSET_SUFFIXES` are ever left out.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

__all__ = ["BINARY_ASSET_SUFFIXES", "prune_robosuite_tree", "robosuite_root", "used_asset_files"]

BINARY_ASSET_SUFFIXES = frozenset({".obj", ".stl", ".msh", ".png", ".jpg", ".jpeg", ".dae", ".ply", ".hdr"})
_FILE_ATTR = re.compile(r'\bfile="([^"]+)"')


def robosuite_root() -> Path:
    """The installed robosuite package's folder."""
    import robosuite

    return Path(robosuite.__file__).resolve().parent


def used_asset_files(tasks: Iterable[str], *, image_size: int = 32) -> set[str]:
    """Files (paths relative to robosuite's package folder) that the models of ``tasks``
    (robosuite tasks of :data:`gap_rl.envs.TASKS`) load, after a reset.

    Each task is built with masks, as collection builds it, and reset once (which renders
    its cameras).
    """
    from . import TASKS, make_env

    root = robosuite_root()
    used: set[str] = set()
    for task in tasks:
        if task not in TASKS or TASKS[task].simulator != "robosuite":
            robosuite_tasks = sorted(t for t, s in TASKS.items() if s.simulator == "robosuite")
            raise ValueError(f"used_asset_files: {task!r} is not a robosuite task; robosuite tasks: {robosuite_tasks}")
        env = make_env(task, image_size=image_size, masks=True)
        try:
            env.reset()
            xml = env.backend.env.model.get_xml()
        finally:
            env.close()
        for ref in _FILE_ATTR.findall(xml):
            path = Path(ref).resolve()
            if not path.is_relative_to(root):
                raise ValueError(f"used_asset_files({task!r}): model file {ref} lies outside robosuite ({root})")
            if not path.is_file():
                raise FileNotFoundError(f"used_asset_files({task!r}): model file {ref} does not exist")
            used.add(path.relative_to(root).as_posix())
    return used


def prune_robosuite_tree(package_dir: str | os.PathLike, keep: Iterable[str]) -> dict:
    """Delete, under a copy of robosuite's package folder, every binary asset (meshes,
    textures) not named in ``keep``; everything else stays. Returns counts and bytes.

    A name in ``keep`` that the folder lacks is an error: the copy is of another robosuite
    version than the one the asset list was read from.
    """
    package_dir = Path(package_dir)
    if not (package_dir / "__init__.py").is_file() or not (package_dir / "models" / "assets").is_dir():
        raise FileNotFoundError(f"prune_robosuite_tree: {package_dir} is not a robosuite package folder")
    keep = set(keep)
    missing = sorted(k for k in keep if not (package_dir / k).is_file())
    if missing:
        raise FileNotFoundError(f"prune_robosuite_tree: {package_dir} lacks {len(missing)} kept file(s), e.g. {missing[:3]}")
    removed = kept = removed_bytes = 0
    for dirpath, _, filenames in os.walk(package_dir):
        for name in filenames:
            path = Path(dirpath) / name
            if path.suffix.lower() not in BINARY_ASSET_SUFFIXES:
                continue
            if path.relative_to(package_dir).as_posix() in keep:
                kept += 1
                continue
            removed_bytes += path.stat().st_size
            path.unlink()
            removed += 1
    return {"kept_files": kept, "removed_files": removed, "removed_bytes": removed_bytes}
