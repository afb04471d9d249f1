from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from gap_rl.models.backbones.base import images_from_pixels
from gap_rl.models.unet1d import ConditionalUnet1D
from gap_rl.transforms.keypoints import apply_adapters, cat_cameras, output_leaf
from gap_rl.policy.normalizer import MinMaxNormalizer


class EndToEndEncoder(nn.Module):
    """Trainable backbone then pooler, on raw uint8 frames ``[..., H, W, 3]``."""

    def __init__(self, backbone: nn.Module, pooler: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.pooler = pooler
        self.flat_dim = pooler.flat_dim

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.pooler(self.backbone(images_from_pixels(pixels)))


class ObservationEncoder(nn.Module):
    """Per-camera adapters, their outputs joined across cameras, flattened with proprio.

    Reads ``(cam, in_key)`` ``[B, history, C, h, w]`` (features, or pixels when a
    camera's module starts with a trainable backbone) and ``proprio_key``
    ``[B, history, D]`` (already normalised); returns ``[B, history * (sum flat + D)]``.
    Each camera has its own module, as in the paper (§IV). The adapters run as TensorDict
    modules (:func:`~gap_rl.transforms.keypoints.adapter_modules`) and their outputs are
    joined at ``out_key`` (``"keypoints"`` ``[B, history, sum K, 2]`` for keypoint adapters,
    ``"embedding"`` for vector poolers) by the same concatenation the env pipeline uses. When
    the input already holds ``out_key`` (an env with ``KeypointEncoder`` and ``CatKeypoints``
    in its transforms), that entry is read instead.
    """

    def __init__(
        self,
        poolers: Mapping[str, nn.Module],
        *,
        history: int,
        proprio_dim: int,
        in_key: str = "features",
        proprio_key: str = "observation",
    ):
        super().__init__()
        self.cameras = list(poolers)
        self.poolers = nn.ModuleDict(dict(poolers))
        self.history = history
        self.in_key = in_key
        self.proprio_key = proprio_key
        leaves = {output_leaf(p) for p in poolers.values()}
        if len(leaves) != 1:
            raise ValueError(f"ObservationEncoder: the cameras' poolers must all give keypoints or all vectors, "
                             f"got {sorted(leaves)}")
        self.out_key = leaves.pop()
        per_step = sum(p.flat_dim for p in poolers.values()) + proprio_dim
        self.out_dim = history * per_step

    def pooled(self, td: TensorDictBase) -> torch.Tensor:
        """The joined per-camera outputs ``[B, history, ...]``, computed unless already in ``td``."""
        if self.out_key not in td.keys():
            inputs = [(cam, self.in_key) for cam in self.cameras]
            td = apply_adapters(self.poolers, td.select(*inputs, strict=False), self.in_key, self.out_key)
            td = cat_cameras(self.cameras, self.out_key)(td)
        joined = td.get(self.out_key)
        if joined.shape[1] != self.history:
            raise ValueError(f"ObservationEncoder: {self.out_key!r} has history {joined.shape[1]}, "
                             f"expected {self.history}")
        return joined

    def forward(self, td: TensorDictBase, proprio: torch.Tensor) -> torch.Tensor:
        pooled = self.pooled(td)
        return torch.cat([pooled.flatten(2), proprio], dim=-1).flatten(1)


class DiffusionPolicy(nn.Module):
    """Observation encoder + conditional U-Net + the normalisers of actions and proprio."""

    def __init__(
        self,
        encoder: ObservationEncoder,
        *,
        action_dim: int,
        proprio_dim: int,
        horizon: int = 16,
        down_dims: Sequence[int] = (256, 512, 1024),
        step_embed_dim: int = 256,
        kernel_size: int = 5,
    ):
        super().__init__()
        self.encoder = encoder
        self.horizon = horizon
        self.action_dim = action_dim
        self.unet = ConditionalUnet1D(
            action_dim, encoder.out_dim, down_dims=tuple(down_dims), step_embed_dim=step_embed_dim,
            kernel_size=kernel_size,
        )
        self.action_normalizer = MinMaxNormalizer(action_dim)
        self.proprio_normalizer = MinMaxNormalizer(proprio_dim)

    def condition(self, td: TensorDictBase) -> torch.Tensor:
        proprio = self.proprio_normalizer.normalize(td.get(self.encoder.proprio_key))
        return self.encoder(td, proprio)

    def denoise(self, noisy_actions: torch.Tensor, step: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.unet(noisy_actions, step, cond)


def build_diffusion_policy(poolers: Mapping[str, nn.Module], *, in_key: str, proprio_dim: int, action_dim: int,
                           policy_cfg: Mapping) -> DiffusionPolicy:
    """The Diffusion Policy over per-camera ``poolers`` (the one place its settings are read)."""
    encoder = ObservationEncoder(poolers, history=int(policy_cfg.get("history", 2)), proprio_dim=proprio_dim,
                                 in_key=in_key)
    return DiffusionPolicy(
        encoder, action_dim=action_dim, proprio_dim=proprio_dim, horizon=int(policy_cfg.get("horizon", 16)),
        down_dims=tuple(policy_cfg.get("down_dims", (256, 512, 1024))),
        step_embed_dim=int(policy_cfg.get("step_embed_dim", 256)),
    )
