from __future__ import annotations

import math

import torch
from torch import nn

from gap_rl.geometry import pixel_centres


class SpatialSoftmax(nn.Module):
    """Expected (x, y) of each channel's softmax over its h x w cells.

    ``[..., K, h, w] -> [..., K, 2]`` in the pixel-centre [-1, 1] convention of
    :mod:`gap_rl.geometry`. The temperature divides the logits; when learnable it is
    stored as a log so it stays positive.
    """

    def __init__(self, temperature: float = 1.0, learnable_temperature: bool = False):
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        log_t = torch.tensor(math.log(temperature))
        if learnable_temperature:
            self.log_temperature = nn.Parameter(log_t)
        else:
            self.register_buffer("log_temperature", log_t)

    @property
    def temperature(self) -> torch.Tensor:
        return self.log_temperature.exp()

    def forward(self, activations: torch.Tensor) -> torch.Tensor:
        if activations.dim() < 3:
            raise ValueError(
                f"SpatialSoftmax expects [..., K, h, w], got shape {tuple(activations.shape)}"
            )
        h, w = activations.shape[-2:]
        logits = activations.flatten(-2) / self.temperature
        attention = logits.softmax(dim=-1).unflatten(-1, (h, w))
        xs = pixel_centres(w, device=activations.device, dtype=attention.dtype)
        ys = pixel_centres(h, device=activations.device, dtype=attention.dtype)
        x = (attention.sum(dim=-2) * xs).sum(dim=-1)
        y = (attention.sum(dim=-1) * ys).sum(dim=-1)
        return torch.stack((x, y), dim=-1)
