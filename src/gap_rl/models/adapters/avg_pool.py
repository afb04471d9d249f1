from __future__ import annotations

import torch
from torch import nn

from gap_rl.models.adapters._batching import flatten_leading


class GlobalAvgPool(nn.Module):
    """Mean over the feature map's cells, then a linear projection: ``[..., C, h, w] -> [..., D]``.

    The "Global Avg. Pooling" pooler of the paper's backbone figure.
    """

    def __init__(self, in_channels: int, out_dim: int | None = 64):
        super().__init__()
        self.in_channels = in_channels
        self.proj = nn.Identity() if out_dim is None else nn.Linear(in_channels, out_dim)
        self.flat_dim = in_channels if out_dim is None else out_dim

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        flat, lead = flatten_leading(features, 3)
        if flat.shape[1] != self.in_channels:
            raise ValueError(
                f"GlobalAvgPool built for {self.in_channels} channels, got {tuple(features.shape)}"
            )
        pooled = self.proj(flat.mean(dim=(-2, -1)))
        return pooled.reshape(*lead, -1)
