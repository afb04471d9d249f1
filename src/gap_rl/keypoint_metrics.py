"""Numbers that say whether keypoint groups sit on their entities or have collapsed."""

from __future__ import annotations

import torch

from gap_rl.geometry import to_pixels


def _split_groups(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    k = keypoints.shape[-2]
    if k % num_groups:
        raise ValueError(f"{k} keypoints cannot be split into {num_groups} equal groups")
    return keypoints.reshape(*keypoints.shape[:-2], num_groups, k // num_groups, 2)


def on_mask_fraction(keypoints: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """Per entity, the share of its group's keypoints whose pixel lies on its mask.

    ``keypoints [N, K, 2]``, ``masks [N, M, H, W]`` bool -> ``[M]``; samples whose mask m
    is empty do not count for entity m (NaN if it is empty everywhere).
    """
    n, m, height, width = masks.shape
    groups = _split_groups(keypoints, m)  # [N, M, G, 2]
    px = to_pixels(groups, height, width).round().long()
    col = px[..., 0].clamp(0, width - 1)
    row = px[..., 1].clamp(0, height - 1)
    sample = torch.arange(n, device=masks.device)[:, None, None]
    entity = torch.arange(m, device=masks.device)[None, :, None]
    hits = masks[sample, entity, row, col].float()  # [N, M, G]
    valid = masks.flatten(-2).any(-1).float()  # [N, M]
    return (hits.mean(-1) * valid).sum(0) / valid.sum(0)


def min_pairwise_distance(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    """Mean over samples and keypoints of the distance to the nearest group-mate, ``[M]``."""
    groups = _split_groups(keypoints, num_groups)
    g = groups.shape[-2]
    if g < 2:
        raise ValueError("groups of one keypoint have no pairwise distance")
    dist = torch.cdist(groups, groups)
    dist = dist.masked_fill(torch.eye(g, dtype=torch.bool, device=dist.device), float("inf"))
    return dist.amin(-1).mean(dim=(0, -1))
