"""The compared methods (paper Table I and ablations) as policy constructors.

Every method shares the same Diffusion Policy head; they differ in the pooler between
backbone and policy and in how it is initialised and trained:

==================  ===========================================================
``e2e``             ResNet-50 trained end to end + spatial-softmax adapter
``ss``              frozen backbone + keypoint adapter from scratch
``afa``             frozen backbone + attentive pooler
``gap``             frozen backbone + keypoint adapter initialised by GAP
``avgpool``         frozen backbone + global average pooling
``policy_pretrain`` frozen backbone + adapter pretrained with the action loss on
                    the proxy task, transferred without its diffusion head
==================  ===========================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn

from gap_rl.models.adapters.io import build_adapter
from gap_rl.models.backbones import Backbone
from gap_rl.models.backbones.base import images_from_pixels
from gap_rl.policy import DiffusionPolicy, ObservationEncoder

METHODS = ("e2e", "ss", "afa", "gap", "avgpool", "policy_pretrain")
POOLER_KIND = {"e2e": "keypoint", "ss": "keypoint", "gap": "keypoint", "policy_pretrain": "keypoint",
               "afa": "attentive", "avgpool": "avgpool"}
INIT_FROM_PRETRAINED = {"gap", "policy_pretrain"}
# poolers that policy_pretrain can pretrain with the action loss (adapter.pooler)
PRETRAINABLE_POOLERS = {"ss", "afa"}


class EndToEndEncoder(nn.Module):
    """Trainable backbone then pooler, on raw uint8 frames ``[..., H, W, 3]``."""

    def __init__(self, backbone: Backbone, pooler: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.pooler = pooler
        self.flat_dim = pooler.flat_dim

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.pooler(self.backbone(images_from_pixels(pixels)))


def pooler_kwargs(kind: str, channels: int, adapter_cfg: Mapping) -> dict:
    if kind == "keypoint":
        return {"in_channels": channels, "num_keypoints": int(adapter_cfg.get("num_keypoints", 16)),
                "hidden_channels": int(adapter_cfg.get("hidden_channels", 256)),
                "learnable_temperature": bool(adapter_cfg.get("learnable_temperature", False))}
    if kind == "attentive":
        return {"in_channels": channels, "num_heads": int(adapter_cfg.get("num_heads", 8)),
                "out_dim": int(adapter_cfg.get("out_dim") or 768)}
    return {"in_channels": channels, "out_dim": int(adapter_cfg.get("out_dim") or 64)}


def build_policy(
    method: str,
    *,
    cameras: Sequence[str],
    channels: int,
    proprio_dim: int,
    action_dim: int,
    adapter_cfg: Mapping,
    policy_cfg: Mapping,
    e2e_backbones: Mapping[str, Backbone] | None = None,
    pretrained_adapters: Mapping[str, nn.Module] | None = None,
) -> DiffusionPolicy:
    """The policy of ``method``; ``pretrained_adapters`` initialise gap / policy_pretrain."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
    kind = POOLER_KIND[method]
    if method == "policy_pretrain":
        kind = POOLER_KIND[adapter_cfg.get("pooler", "ss")]
    kwargs = pooler_kwargs(kind, channels, adapter_cfg)
    poolers = {}
    for cam in cameras:
        pooler = build_adapter(kind, **kwargs)
        if method in INIT_FROM_PRETRAINED:
            if pretrained_adapters is None or cam not in pretrained_adapters:
                raise ValueError(f"method {method!r} needs a pretrained adapter for camera {cam!r}")
            pooler.load_state_dict(pretrained_adapters[cam].state_dict())
        if method == "e2e":
            if e2e_backbones is None:
                raise ValueError("method 'e2e' needs its trainable backbones")
            pooler = EndToEndEncoder(e2e_backbones[cam], pooler)
        poolers[cam] = pooler
    encoder = ObservationEncoder(
        poolers, history=int(policy_cfg.get("history", 2)), proprio_dim=proprio_dim,
        in_key="pixels" if method == "e2e" else "features",
    )
    return DiffusionPolicy(
        encoder, action_dim=action_dim, proprio_dim=proprio_dim, horizon=int(policy_cfg.get("horizon", 16)),
        down_dims=tuple(policy_cfg.get("down_dims", (256, 512, 1024))),
        step_embed_dim=int(policy_cfg.get("step_embed_dim", 256)),
    )


def trainable_parameters(policy: DiffusionPolicy) -> dict:
    """Parameter counts of a policy as trained (not of its EMA copy, which has no grads).

    ``encoder_trainable`` is what the paper compares (E-E backbone + adapter vs. adapter).
    """
    def count(module, trainable_only):
        return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)

    return {"trainable": count(policy, True), "total": count(policy, False),
            "encoder_trainable": count(policy.encoder, True)}
