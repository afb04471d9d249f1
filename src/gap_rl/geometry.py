"""Image-plane coordinates shared by keypoints, masks and overlays.

One convention everywhere: x and y lie in [-1, 1], y grows downward, and cell ``i`` of a
row of ``n`` cells sits at ``(2 i + 1) / n - 1`` (pixel centres). A keypoint read off an
h x w feature map and a centroid computed from an H x W mask therefore name the same
point of the image whatever the two resolutions are.
"""

from __future__ import annotations

import torch

IMAGE_AREA = 4.0  # the [-1, 1]^2 image plane


def pixel_centres(n: int, *, device=None, dtype=torch.float32) -> torch.Tensor:
    """Coordinates of the ``n`` cell centres along one image axis."""
    return (2 * torch.arange(n, device=device, dtype=dtype) + 1) / n - 1


def mask_moments(masks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Centroid, area and validity of boolean masks ``[..., H, W]``.

    Returns ``centroid [..., 2]`` (x, y), ``area [...]`` in image-plane units
    (pixel count * 4 / (H W)) and ``valid [...]`` (mask not empty). Empty masks get a
    zero centroid rather than 0/0, so nothing NaN leaves this function.
    """
    if masks.dtype != torch.bool:
        raise TypeError(f"masks must be bool, got {masks.dtype}")
    height, width = masks.shape[-2:]
    weights = masks.to(torch.float32)
    count = weights.sum(dim=(-2, -1))
    xs = pixel_centres(width, device=masks.device)
    ys = pixel_centres(height, device=masks.device)
    safe_count = count.clamp_min(1.0)
    cx = (weights.sum(dim=-2) * xs).sum(dim=-1) / safe_count
    cy = (weights.sum(dim=-1) * ys).sum(dim=-1) / safe_count
    area = count * IMAGE_AREA / (height * width)
    return torch.stack((cx, cy), dim=-1), area, count > 0


def to_pixels(points: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Map [-1, 1] coordinates to continuous pixel coordinates (centre of pixel 0 = 0.0)."""
    x = (points[..., 0] + 1) * width / 2 - 0.5
    y = (points[..., 1] + 1) * height / 2 - 0.5
    return torch.stack((x, y), dim=-1)
