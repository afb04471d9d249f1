"""What a result.json records about the software and machine that produced it."""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
from importlib import metadata

from gap_rl.grid.spec import REPO_ROOT

# distribution name -> key in result.json
PACKAGES = {
    "torch": "torch",
    "torchrl": "torchrl",
    "tensordict": "tensordict",
    "gap_rl": "gap_rl",
    "torchvision": "torchvision",
    "timm": "timm",
    "numpy": "numpy",
    "robosuite": "robosuite",
    "mujoco": "mujoco",
    "mani-skill": "mani_skill",
    "sapien": "sapien",
}


def package_versions() -> dict[str, str | None]:
    out = {}
    for dist, key in PACKAGES.items():
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = None
    out["python"] = platform.python_version()
    return out


def git_state(root=REPO_ROOT) -> dict:
    def git(*args):
        return subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit or None, "dirty": dirty if commit else None}


def host_info() -> dict:
    info = {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "pid": os.getpid(),
        "argv": sys.argv,
    }
    torch = sys.modules.get("torch")  # only if the run already imported it
    if torch is not None:
        try:
            info["cuda_available"] = bool(torch.cuda.is_available())
            if info["cuda_available"]:
                info["cuda_device"] = torch.cuda.get_device_name(0)
                info["cuda_version"] = torch.version.cuda
            info["torch_threads"] = torch.get_num_threads()
        except Exception:  # noqa: BLE001 - host info is best effort
            pass
    return info
