"""Synthetic scenes with exact masks: two shaded discs on a noisy grey background.

Used to check the GAP machinery without a simulator (tests, examples, benchmarks).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

COLOURS = torch.tensor([[0.9, 0.1, 0.1], [0.1, 0.2, 0.9]])  # a red and a blue disc
ENTITIES = ("red_disc", "blue_disc")


def synthetic_scenes(n: int, generator: torch.Generator, size: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` float images ``[n, 3, size, size]`` in [0, 1] and bool masks ``[n, 2, size, size]``.

    Disc radii are 10-13 px at 64 px (scaled with ``size``); the discs lie inside the
    image and never touch (their masks never overlap). The discs are
    shaded across their extent, as lighting shades real objects, so local features can
    tell their parts apart; a flat colour would only mark their rims.
    """
    scale = size / 64
    images = 0.5 + 0.05 * torch.randn(n, 3, size, size, generator=generator)
    masks = torch.zeros(n, 2, size, size, dtype=torch.bool)
    ys, xs = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    for i in range(n):
        r1, r2 = (torch.randint(10, 14, (2,), generator=generator).float() * scale).tolist()
        while True:  # inside the image, with at least 2 px (at 64 px) between the discs
            centres = [torch.randint(int(r + 1), int(size - r - 1), (2,), generator=generator).tolist() for r in (r1, r2)]
            if math.dist(*centres) > r1 + r2 + 2 * scale:
                break
        (cx1, cy1), (cx2, cy2) = centres
        for m, (cx, cy, r) in enumerate(((cx1, cy1, r1), (cx2, cy2, r2))):
            inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= r**2
            masks[i, m] = inside
            u, v = ((xs - cx) / r)[inside], ((ys - cy) / r)[inside]
            images[i][:, inside] = COLOURS[m][:, None] + torch.stack((0.25 * u, 0.25 * v, 0.125 * (u + v)))
    return images.clamp(0, 1), masks


def synthetic_episodes(
    num_episodes: int,
    length: int,
    *,
    cameras=("agentview", "wrist"),
    size: int = 64,
    action_dim: int = 7,
    proprio_dim: int = 9,
    seed: int = 0,
) -> list[TensorDict]:
    """Episodes in the stored-demo format (uint8 pixels, masks, observation, action)."""
    gen = torch.Generator().manual_seed(seed)
    episodes = []
    for _ in range(num_episodes):
        data = {}
        for cam in cameras:
            images, masks = synthetic_scenes(length, gen, size)
            data[cam] = {"pixels": (images.permute(0, 2, 3, 1) * 255).round().to(torch.uint8), "masks": masks}
        data["observation"] = torch.randn(length, proprio_dim, generator=gen)
        data["action"] = torch.rand(length, action_dim, generator=gen) * 2 - 1
        episodes.append(TensorDict(data, batch_size=[length]))
    return episodes
