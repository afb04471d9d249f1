from __future__ import annotations

import torch
from torch import nn


class MinMaxNormalizer(nn.Module):
    """Affine map of each feature from its [min, max] in the training demos to [-1, 1].

    Statistics live in buffers, so they travel with the checkpoint. A feature that is
    constant in the demos (e.g. an unused gripper dim) is only centred, never divided
    by a zero range.
    """

    def __init__(self, dim: int, eps: float = 1e-4):
        super().__init__()
        self.eps = eps
        self.register_buffer("low", -torch.ones(dim))
        self.register_buffer("high", torch.ones(dim))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> "MinMaxNormalizer":
        flat = data.reshape(-1, data.shape[-1]).float()
        if flat.shape[0] == 0:
            raise ValueError("cannot fit a normalizer on no data")
        if not torch.isfinite(flat).all():
            raise ValueError("normalizer statistics: data contains NaN or inf")
        self.low.copy_(flat.amin(0))
        self.high.copy_(flat.amax(0))
        self.fitted.fill_(True)
        return self

    def _scale_offset(self):
        span = self.high - self.low
        scale = torch.where(span > self.eps, 2.0 / span, torch.ones_like(span))
        offset = (self.high + self.low) / 2
        return scale, offset

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset()
        return (x - offset) * scale

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset()
        return x / scale + offset
