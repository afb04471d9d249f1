"""Where a stage runs: the one place device names are read, checked and recorded.

A device is a *where*, not a *what*: it is never part of an artefact's key or a run's
identity. What changes the numbers (bf16 autocast of the backbone) is a separate flag,
:data:`AUTOCAST_CHOICES`, which the feature cache does key on.

Modules are built on the host (a seeded random init is then the same whatever the
device) and moved with ``.to(device)``; :func:`on_host` makes that explicit where a
library builds constant tables while a stage is set up.

Nothing here imports torch at import time, so the grid's planner and the command
lines check device names without loading it.
"""

from __future__ import annotations

import re
from contextlib import contextmanager, nullcontext

__all__ = [
    "AUTOCAST_CHOICES",
    "DEVICE_FORMS",
    "DeviceError",
    "autocast_context",
    "check_autocast",
    "check_device_name",
    "device_record",
    "module_device",
    "on_host",
    "resolve_device",
]

DEVICE_FORMS = "'auto', 'cpu', 'cuda' or 'cuda:N'"
AUTOCAST_CHOICES = (None, "bf16")
_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")
HOST = "cpu"


class DeviceError(ValueError):
    """A device name is malformed, or names a device this machine does not have."""


def check_device_name(name) -> str:
    """``name`` as a canonical string, or :class:`DeviceError` naming it and the accepted forms.

    Checks the form only (a grid with ``device: cuda`` can be planned on a laptop);
    :func:`resolve_device` checks that the device exists.
    """
    if name is None:
        return "auto"
    if type(name).__name__ == "device":  # a torch.device
        name = str(name)
    if not isinstance(name, str) or not _PATTERN.fullmatch(name.strip().lower()):
        raise DeviceError(f"device {name!r}: expected {DEVICE_FORMS}")
    return name.strip().lower()


def resolve_device(name: str | torch.device | None = "auto") -> torch.device:
    """``"auto"`` (or None): CUDA when present, else the CPU; ``"cpu"``, ``"cuda"``, ``"cuda:N"``
    as given, after checking this machine has that device."""
    import torch

    name = check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else HOST)
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise DeviceError(f"device {name!r}: CUDA is not available on this machine "
                              f"(torch {torch.__version__}, built for CUDA {torch.version.cuda}); use 'cpu' or 'auto'")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise DeviceError(f"device {name!r}: this machine has {count} CUDA device(s), cuda:0..cuda:{count - 1}")
    return device


def check_autocast(value) -> str | None:
    if value not in AUTOCAST_CHOICES:
        raise ValueError(f"backbone autocast {value!r}: expected one of {list(AUTOCAST_CHOICES)} "
                         "(null: full precision)")
    return value


def autocast_context(device: torch.device, autocast: str | None):
    """bf16 autocast on ``device`` for ``autocast == "bf16"``, else a no-op context."""
    import torch

    if check_autocast(autocast) is None:
        return nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of a module's first parameter (or buffer); the host for a module with neither."""
    import torch

    for tensor in module.parameters():
        return tensor.device
    for tensor in module.buffers():
        return tensor.device
    return torch.device(HOST)


@contextmanager
def on_host():
    """Tensors created without an explicit device land on the host in this block,
    whatever ``torch.set_default_device`` says."""
    import torch

    with torch.device(HOST):
        yield


def device_record(device: torch.device, autocast: str | None = None) -> dict:
    """What a result records about where it ran: the device, the GPU's name, the autocast flag."""
    import torch

    device = torch.device(device)
    record = {"device": str(device), "gpu": None, "backbone_autocast": autocast}
    if device.type == "cuda":
        index = device.index if device.index is not None else torch.cuda.current_device()
        record["device"] = f"cuda:{index}"
        record["gpu"] = torch.cuda.get_device_name(index)
    return record
