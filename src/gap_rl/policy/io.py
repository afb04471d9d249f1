"""Trained policies on disk: EMA weights in safetensors plus what rebuilds the modules.

A folder with ``policy.safetensors`` and ``policy.json``::

    {"method": "gap", "cameras": [...], "channels": 256, "proprio_dim": 9, "action_dim": 7,
     "adapter": {...}, "policy": {...}, "backbone": {name, kwargs, init_seed, provenance}, ...}

The normalisers' statistics are buffers of the policy, so they are in the weights file.
"""

from __future__ import annotations

import json
from pathlib import Path

from safetensors.torch import load_file, save_file

from gap_rl.atomic import atomic_write, atomic_write_json
from gap_rl.models.adapters.io import adapter_spec, build_adapter
from gap_rl.policy.model import DiffusionPolicy, EndToEndEncoder, build_diffusion_policy

WEIGHTS_FILE = "policy.safetensors"
META_FILE = "policy.json"
REQUIRED = ("method", "cameras", "channels", "proprio_dim", "action_dim", "adapter", "policy", "backbone")


def policy_meta(method: str, cameras, channels: int, episodes, adapter_cfg: dict, policy_cfg: dict,
                backbone: dict, **extra) -> dict:
    """The description :func:`load_policy` rebuilds a policy from (dims read off the demos)."""
    return {"method": method, "cameras": list(cameras), "channels": int(channels),
            "proprio_dim": int(episodes[0]["observation"].shape[-1]), "action_dim": int(episodes[0]["action"].shape[-1]),
            "adapter": dict(adapter_cfg), "policy": dict(policy_cfg), "backbone": backbone, **extra}


def image_size_for(meta: dict, requested: int | None) -> int:
    """The frame size to run a saved policy at: ``requested`` when given (a warning when it
    differs from the size the policy trained at), else the recorded one, else the run
    config's default (policies saved before the size was recorded)."""
    import sys

    from gap_rl.config import DataConfig

    trained = meta.get("image_size")
    if requested is None:
        return int(trained) if trained is not None else DataConfig().image_size
    if trained is not None and int(requested) != int(trained):
        print(f"warning: the policy trained on {trained} px frames; running it at {requested} px", file=sys.stderr)
    return int(requested)


def save_policy(folder: str | Path, policy: DiffusionPolicy, meta: dict) -> Path:
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"policy meta lacks {missing}")
    folder = Path(folder)
    save_policy_weights(folder / WEIGHTS_FILE, policy)
    atomic_write_json(folder / META_FILE, {**meta, "encoder": describe_encoder(policy)})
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
    """Rebuild a saved policy (and, when its backbones trained, their architecture) from
    the ``encoder`` description :func:`save_policy` recorded; the weights file then
    fills in every parameter."""
    from gap_rl.models.backbones.factory import backbone_from_meta

    folder = Path(folder)
    for name in (META_FILE, WEIGHTS_FILE):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"policy folder {folder} has no {name}")
    meta = json.loads((folder / META_FILE).read_text())
    missing = [k for k in (*REQUIRED, "encoder") if k not in meta]
    if missing:
        raise ValueError(f"{folder / META_FILE} lacks {missing} (saved by an older gap_rl? retrain or re-save it)")
    encoder = meta["encoder"]
    poolers = {}
    for cam in meta["cameras"]:
        spec = encoder["poolers"][cam]
        pooler = build_adapter(spec["kind"], **spec["kwargs"])
        if encoder["inputs"] == "pixels":  # the trained backbone's weights are in the policy file
            pooler = EndToEndEncoder(backbone_from_meta(meta["backbone"]), pooler)
        poolers[cam] = pooler
    policy = build_diffusion_policy(poolers, in_key=encoder["inputs"], proprio_dim=meta["proprio_dim"],
                                    action_dim=meta["action_dim"], policy_cfg=meta["policy"])
    state = load_file(str(folder / WEIGHTS_FILE))
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise ValueError(f"{folder / WEIGHTS_FILE} does not fit the policy described in {META_FILE}: {err}") from err
    return policy.eval(), meta


def frozen_backbone(meta: dict, weights="meta"):
    """The frozen backbone that feeds a policy saved with ``meta`` (its ``policy.json``), or
    ``None`` when the policy trains its own (``encoder.inputs == "pixels"``: the backbone is
    inside the policy). ``weights``: ``"meta"``, the weights the meta records
    (:func:`gap_rl.viz.predictor.weights_from_meta`); else ``None`` / ``"pretrained"`` / a path."""
    from gap_rl.models.backbones.factory import backbone_from_meta
    from gap_rl.viz.predictor import weights_from_meta

    if meta["encoder"]["inputs"] != "features":
        return None
    if isinstance(weights, str) and weights == "meta":
        weights = weights_from_meta(meta["backbone"])
    return backbone_from_meta(meta["backbone"], weights)


def describe_encoder(policy: DiffusionPolicy) -> dict:
    """What rebuilds the policy's observation encoder: its input and each camera's pooler."""
    enc = policy.encoder
    poolers = {}
    for cam in enc.cameras:
        module = enc.poolers[cam]
        poolers[cam] = adapter_spec(module.pooler if isinstance(module, EndToEndEncoder) else module)
    return {"inputs": enc.in_key, "poolers": poolers}
