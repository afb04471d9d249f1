from __future__ import annotations

import torch
from torch import nn

from gap_rl.models.adapters._batching import flatten_leading
from gap_rl.models.adapters.spatial_softmax import SpatialSoftmax

_ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "silu": nn.SiLU}


class KeypointAdapter(nn.Module):
    """The paper's spatial adapter f_A (§III-B).

    3x3 conv (C -> hidden) -> nonlinearity -> 1x1 conv (hidden -> K) -> spatial softmax.
    ``[..., C, h, w] -> [..., K, 2]``. With C=768 (VC-1 ViT-B) and hidden=256 it has
    1.77M parameters, the paper's "about 2M".
    """

    def __init__(
        self,
        in_channels: int,
        num_keypoints: int = 16,
        hidden_channels: int = 256,
        activation: str = "relu",
        temperature: float = 1.0,
        learnable_temperature: bool = False,
    ):
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        if num_keypoints < 1:
            raise ValueError(f"num_keypoints must be >= 1, got {num_keypoints}")
        self.in_channels = in_channels
        self.num_keypoints = num_keypoints
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, hidden_channels, kernel_size=3, padding=1),
            _ACTIVATIONS[activation](),
            nn.Conv2d(hidden_channels, num_keypoints, kernel_size=1),
        )
        self.spatial_softmax = SpatialSoftmax(temperature, learnable_temperature)

    @property
    def flat_dim(self) -> int:
        return 2 * self.num_keypoints

    def heatmaps(self, features: torch.Tensor) -> torch.Tensor:
        """The K activation maps Phi ``[..., K, h, w]`` before the softmax."""
        flat, lead = flatten_leading(features, 3)
        if flat.shape[1] != self.in_channels:
            raise ValueError(
                f"KeypointAdapter built for {self.in_channels} channels, got features of shape "
                f"{tuple(features.shape)}"
            )
        # channels-last: oneDNN's 3x3 convolution (forward and weight gradient) is ~10% faster on CPU
        maps = self.conv(flat.contiguous(memory_format=torch.channels_last))
        return maps.reshape(*lead, *maps.shape[1:])

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.spatial_softmax(self.heatmaps(features))
