"""Trained policies on disk: EMA weights in safetensors plus what rebuilds the modules.

A folder with ``policy.safetensors`` and ``policy.json``::

    {"method": "gap", "cameras": [...], "channels": 256, "proprio_dim": 9, "action_dim": 7,
     "adapter": {...}, "policy": {...}, "backbone": {name, kwargs, init_seed, provenance}, ...}

The normalisers' statistics are buffers of the policy, so they are in the weights file.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from gap_rl.atomic import atomic_write, atomic_write_json
from gap_rl.policy.model import DiffusionPolicy

WEIGHTS_FILE = "policy.safetensors"
META_FILE = "policy.json"
REQUIRED = ("method", "cameras", "channels", "proprio_dim", "action_dim", "adapter", "policy", "backbone")


def policy_meta(method: str, cameras, channels: int, episodes, adapter_cfg: dict, policy_cfg: dict,
                backbone: dict, **extra) -> dict:
    """The description :func:`load_policy` rebuilds a policy from (dims read off the demos)."""
    return {"method": method, "cameras": list(cameras), "channels": int(channels),
            "proprio_dim": int(episodes[0]["observation"].shape[-1]), "action_dim": int(episodes[0]["action"].shape[-1]),
            "adapter": dict(adapter_cfg), "policy": dict(policy_cfg), "backbone": backbone, **extra}


def save_policy(folder: str | Path, policy: DiffusionPolicy, meta: dict) -> Path:
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"policy meta lacks {missing}")
    folder = Path(folder)
    save_policy_weights(folder / WEIGHTS_FILE, policy)
    atomic_write_json(folder / META_FILE, meta)
    return folder


def save_policy_weights(path: str | Path, policy: DiffusionPolicy) -> Path:
    """The policy's weights alone (a snapshot of a training run), atomically."""
    tensors = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    return atomic_write(Path(path), lambda tmp: save_file(tensors, tmp))


def load_policy_weights(path: str | Path, policy: DiffusionPolicy) -> DiffusionPolicy:
    """Load a :func:`save_policy_weights` file into ``policy`` (same architecture)."""
    try:
        policy.load_state_dict(load_file(str(path)), strict=True)
    except RuntimeError as err:
        raise ValueError(f"policy weights {path} do not fit this policy: {err}") from err
    return policy


def load_policy(folder: str | Path, *, weights="meta") -> tuple[DiffusionPolicy, dict]:
    """Rebuild a saved policy (and, for ``e2e``, its trainable backbones)."""
    from gap_rl.methods import build_policy
    from gap_rl.models.backbones.factory import backbone_from_meta

    folder = Path(folder)
    for name in (META_FILE, WEIGHTS_FILE):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"policy folder {folder} has no {name}")
    meta = json.loads((folder / META_FILE).read_text())
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"{folder / META_FILE} lacks {missing}")
    e2e = None
    if meta["method"] == "e2e":
        # trained weights come from the policy file; the build only gives the architecture
        e2e = {cam: backbone_from_meta(meta["backbone"]) for cam in meta["cameras"]}
    policy = build_policy(
        meta["method"], cameras=meta["cameras"], channels=meta["channels"], proprio_dim=meta["proprio_dim"],
        action_dim=meta["action_dim"], adapter_cfg=meta["adapter"], policy_cfg=meta["policy"], e2e_backbones=e2e,
        pretrained_adapters=_placeholder_adapters(meta),
    )
    state = load_file(str(folder / WEIGHTS_FILE))
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise ValueError(f"{folder / WEIGHTS_FILE} does not fit the policy described in {META_FILE}: {err}") from err
    return policy.eval(), meta


def _placeholder_adapters(meta: dict):
    """gap / policy_pretrain policies are built from pretrained adapters; the saved
    weights overwrite them, so freshly built ones of the right shape stand in."""
    from gap_rl.methods import INIT_FROM_PRETRAINED, POOLER_KIND, pooler_kwargs
    from gap_rl.models.adapters.io import build_adapter

    if meta["method"] not in INIT_FROM_PRETRAINED:
        return None
    kind = POOLER_KIND[meta["adapter"].get("pooler", "ss")] if meta["method"] == "policy_pretrain" else "keypoint"
    return {cam: build_adapter(kind, **pooler_kwargs(kind, meta["channels"], meta["adapter"])) for cam in meta["cameras"]}
