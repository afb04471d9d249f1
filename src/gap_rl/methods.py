"""The compared methods (paper Table I and ablations) as policy constructors.

Every method shares the same Diffusion Policy head; they differ in the pooler between
backbone and policy and in how it is initialised and trained:

==================  ===========================================================
``e2e``             ResNet-50 trained end to end + spatial-softmax adapter
``ss``              frozen backbone + keypoint adapter from scratch
``afa``             frozen backbone + attentive pooler
``gap``             frozen backbone + keypoint adapter initialised by GAP
``gap_frozen``      frozen backbone + GAP's keypoint adapter kept fixed (only the
                    policy head learns): an ablation of GAP's fine-tuning
``avgpool``         frozen backbone + global average pooling
``policy_pretrain`` frozen backbone + adapter pretrained with the action loss on
                    the proxy task, transferred without its diffusion head
==================  ===========================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the method table itself stays torch-free: grid reports read it
    from torch import nn

    from gap_rl.models.backbones import Backbone
    from gap_rl.policy import DiffusionPolicy


@dataclass(frozen=True)
class Method:
    """What sets a method apart: its pooler, where that pooler's initial weights come
    from, and whether the backbone trains (then the policy reads frames, not cached
    features). Code asks these questions of the record, never of the method's name."""

    name: str
    description: str
    pooler: str | None  # adapter kind; None: the run's ``adapter.pooler`` picks it (ss | afa)
    init_from: str | None = None  # the shared artefact whose adapter initialises the pooler
    trains_backbone: bool = False
    trains_pooler: bool = True  # False: the pooler keeps its initial (pre-trained) weights

    @property
    def reads_proxy(self) -> bool:
        """Whether the run's ``proxy`` settings change what it computes."""
        return self.init_from is not None

    def pooler_kind(self, adapter_cfg: Mapping) -> str:
        return self.pooler or POOLER_CHOICES[adapter_cfg.get("pooler", "ss")]

    @property
    def inputs(self) -> str:
        """The per-camera entry the policy reads: ``"pixels"`` or ``"features"``."""
        return "pixels" if self.trains_backbone else "features"

    def has_keypoints(self, adapter_cfg: Mapping) -> bool:
        """Whether its keypoints sit on a frozen backbone's map (the keypoint metrics apply)."""
        return not self.trains_backbone and self.pooler_kind(adapter_cfg) == "keypoint"


# adapter.pooler values for methods that let the run pick (policy_pretrain)
POOLER_CHOICES = {"ss": "keypoint", "afa": "attentive"}

METHODS: dict[str, Method] = {m.name: m for m in (
    Method("e2e", "ResNet trained end to end + spatial-softmax adapter", "keypoint", trains_backbone=True),
    Method("ss", "frozen backbone + keypoint adapter from scratch", "keypoint"),
    Method("afa", "frozen backbone + attentive pooler", "attentive"),
    Method("gap", "frozen backbone + keypoint adapter initialised by GAP", "keypoint", init_from="gap_adapter"),
    Method("gap_frozen", "frozen backbone + GAP keypoint adapter kept fixed", "keypoint", init_from="gap_adapter",
           trains_pooler=False),
    Method("avgpool", "frozen backbone + global average pooling", "avgpool"),
    Method("policy_pretrain", "frozen backbone + adapter pretrained with the action loss on the proxy task, "
           "transferred without its diffusion head", None, init_from="proxy_policy_adapter"),
)}
INIT_FROM_PRETRAINED = {name for name, m in METHODS.items() if m.init_from}
PRETRAINABLE_POOLERS = set(POOLER_CHOICES)


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; expected one of {list(METHODS)}")
    return METHODS[name]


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
    from gap_rl.models.adapters.io import build_adapter
    from gap_rl.policy import EndToEndEncoder, build_diffusion_policy

    m = get_method(method)
    kind = m.pooler_kind(adapter_cfg)
    kwargs = pooler_kwargs(kind, channels, adapter_cfg)
    poolers = {}
    for cam in cameras:
        pooler = build_adapter(kind, **kwargs)
        if m.init_from:
            if pretrained_adapters is None or cam not in pretrained_adapters:
                raise ValueError(f"method {method!r} needs a pretrained adapter for camera {cam!r}")
            pooler.load_state_dict(pretrained_adapters[cam].state_dict())
        if not m.trains_pooler:
            pooler.requires_grad_(False)
        if m.trains_backbone:
            if e2e_backbones is None:
                raise ValueError(f"method {method!r} needs its trainable backbones")
            pooler = EndToEndEncoder(e2e_backbones[cam], pooler)
        poolers[cam] = pooler
    return build_diffusion_policy(poolers, in_key=m.inputs, proprio_dim=proprio_dim, action_dim=action_dim,
                                  policy_cfg=policy_cfg)


def trainable_parameters(policy: DiffusionPolicy) -> dict:
    """Parameter counts of a policy as trained (not of its EMA copy, which has no grads).

    ``encoder_trainable`` is what the paper compares (E-E backbone + adapter vs. adapter).
    """
    def count(module, trainable_only):
        return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)

    return {"trainable": count(policy, True), "total": count(policy, False),
            "encoder_trainable": count(policy.encoder, True)}
