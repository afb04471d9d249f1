"""Adapter checkpoints: per-camera weights in safetensors plus a JSON description.

A checkpoint is a folder with ``adapter.safetensors`` (keys ``<camera>.<param>``) and
``adapter.json``::

    {"kind": "keypoint" | "attentive" | "avgpool",
     "kwargs": {...constructor arguments...},
     "cameras": ["agentview", "wrist"],
     "entities": {"agentview": ["robot", "cube"], ...},   # keypoint group order
     "backbone": {"name": ..., "kwargs": {...}, "provenance": {...}},
     ... anything else the producer records (steps, losses, seeds)}
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from gap_rl.atomic import atomic_write, atomic_write_json
from gap_rl.models.adapters.attentive_pooler import AttentivePooler
from gap_rl.models.adapters.avg_pool import GlobalAvgPool
from gap_rl.models.adapters.keypoint_adapter import KeypointAdapter

ADAPTER_KINDS = {"keypoint": KeypointAdapter, "attentive": AttentivePooler, "avgpool": GlobalAvgPool}
WEIGHTS_FILE = "adapter.safetensors"
META_FILE = "adapter.json"


def build_adapter(kind: str, **kwargs) -> torch.nn.Module:
    """An adapter of ``kind``; it remembers ``kind`` and ``kwargs`` (:func:`adapter_spec`)."""
    if kind not in ADAPTER_KINDS:
        raise ValueError(f"unknown adapter kind {kind!r}; expected one of {sorted(ADAPTER_KINDS)}")
    module = ADAPTER_KINDS[kind](**kwargs)
    module.adapter_spec = {"kind": kind, "kwargs": dict(kwargs)}
    return module


def adapter_spec(module: torch.nn.Module) -> dict:
    """``{"kind", "kwargs"}`` that rebuild ``module`` (made by :func:`build_adapter`)."""
    spec = getattr(module, "adapter_spec", None)
    if spec is None:
        raise ValueError(f"{type(module).__name__} was not made by build_adapter: its constructor arguments are unknown")
    return spec


def save_adapters(folder: str | Path, adapters: Mapping[str, torch.nn.Module], meta: dict) -> Path:
    """Write the per-camera adapters and their description (both atomically)."""
    for key in ("kind", "kwargs"):
        if key not in meta:
            raise ValueError(f"adapter meta needs {key!r}")
    folder = Path(folder)
    tensors = {
        f"{cam}.{name}": value.detach().cpu().contiguous()
        for cam, module in adapters.items()
        for name, value in module.state_dict().items()
    }
    atomic_write(folder / WEIGHTS_FILE, lambda tmp: save_file(tensors, tmp))
    atomic_write_json(folder / META_FILE, {**meta, "cameras": list(adapters)})
    return folder


def load_adapters(folder: str | Path) -> tuple[dict[str, torch.nn.Module], dict]:
    """Rebuild the adapters saved by :func:`save_adapters`; returns (camera -> module, meta)."""
    folder = Path(folder)
    meta_path, weights_path = folder / META_FILE, folder / WEIGHTS_FILE
    for path in (meta_path, weights_path):
        if not path.is_file():
            raise FileNotFoundError(f"adapter checkpoint {folder} has no {path.name}")
    meta = json.loads(meta_path.read_text())
    tensors = load_file(str(weights_path))
    adapters = {}
    for cam in meta["cameras"]:
        module = build_adapter(meta["kind"], **meta["kwargs"])
        prefix = f"{cam}."
        state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        try:
            module.load_state_dict(state, strict=True)
        except RuntimeError as err:  # missing, unexpected or mis-shaped tensors
            raise ValueError(
                f"{weights_path}: camera {cam!r} does not fit a {meta['kind']} adapter with "
                f"{meta['kwargs']}: {err}"
            ) from err
        adapters[cam] = module
    return adapters, meta


def adapter_record(folder: str | Path, meta: dict) -> dict:
    """What identifies the adapters saved in ``folder`` (``meta`` as :func:`load_adapters` returned
    it), for the result of a run they initialise: the digest of their weights file (two runs with
    equal digests started from the same weights, wherever the adapter was pre-trained) and the
    demos its pre-training saw, as it recorded them."""
    from gap_rl.models.backbones.weights import sha256

    return {"weights_sha256": sha256(Path(folder) / WEIGHTS_FILE),
            "pretraining_data": (meta.get("pretraining") or {}).get("data")}
