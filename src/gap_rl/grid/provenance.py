"""What a result.json records about the software and machine that produced it."""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
from importlib import metadata

from gap_rl.grid.spec import REPO_ROOT
from gap_rl.numerics import cpu_numerics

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


# System packages whose version can change a rendered frame: Mesa's software GL (robosuite via
# EGL/OSMesa) and Vulkan (SAPIEN) drivers, as scripts/install_system_packages.sh installs them.
RENDERER_PACKAGES = ("libgl1-mesa-dri", "libegl-mesa0", "libosmesa6", "mesa-vulkan-drivers")
# Vector extensions a numerical library may dispatch on (physics and BLAS results can differ in
# their last bits between hosts with and without them).
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f")


def cpu_description(cpuinfo: str = "/proc/cpuinfo") -> dict:
    """``{"model": ..., "simd": [...]}`` from the first processor of ``cpuinfo``; ``None`` values
    where the file is missing (not Linux) or says nothing."""
    try:
        text = open(cpuinfo, encoding="utf-8", errors="replace").read()
    except OSError:
        return {"model": None, "simd": None}
    fields = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block is enough
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = fields.get("flags")
    return {"model": fields.get("model name") or None,
            "simd": [f for f in SIMD_FLAGS if f in flags.split()] if flags is not None else None}


def system_package_versions(names=RENDERER_PACKAGES, query=("dpkg-query", "-W", "-f=${Version}")) -> dict:
    """Installed version of each Debian package in ``names``, ``None`` where it is not installed
    or there is no dpkg (another distribution)."""
    out = {}
    for name in names:
        try:
            done = subprocess.run([*query, name], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            out[name] = None
            continue
        out[name] = (done.stdout.strip() or None) if done.returncode == 0 else None
    return out


def software_record() -> dict:
    """What a result records of what made it: package versions, the git state and the host
    (its CPU numerics included)."""
    return {"versions": package_versions(), "git": git_state(), "host": host_info()}


def host_info() -> dict:
    info = {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpu": cpu_description(),
        "renderer_packages": system_package_versions(),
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
            info["cpu_numerics"] = cpu_numerics()
        except Exception:  # noqa: BLE001 - host info is best effort
            pass
    return info
