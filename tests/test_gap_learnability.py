"""GAP moves keypoints onto masks: synthetic shapes, frozen random conv backbone."""

import pytest
import torch
from torch import nn

from gap_rl.keypoint_metrics import min_pairwise_distance, on_mask_fraction
from gap_rl.models.adapters import KeypointAdapter
from gap_rl.objectives import GAPLoss
from tensordict import TensorDict

SIZE = 64
COLOURS = torch.tensor([[0.9, 0.1, 0.1], [0.1, 0.2, 0.9]])  # a red and a blue disc


def synthetic_scenes(n: int, generator: torch.Generator):
    """Grey noisy background with two shaded discs at random, non-overlapping places."""
    images = 0.5 + 0.05 * torch.randn(n, 3, SIZE, SIZE, generator=generator)
    masks = torch.zeros(n, 2, SIZE, SIZE, dtype=torch.bool)
    ys, xs = torch.meshgrid(torch.arange(SIZE), torch.arange(SIZE), indexing="ij")
    for i in range(n):
        while True:
            (cx1, cy1, cx2, cy2) = torch.randint(14, SIZE - 14, (4,), generator=generator).tolist()
            if abs(cx1 - cx2) > 24 or abs(cy1 - cy2) > 24:
                break
        r1, r2 = torch.randint(10, 14, (2,), generator=generator).tolist()
        masks[i, 0] = (xs - cx1) ** 2 + (ys - cy1) ** 2 <= r1**2
        masks[i, 1] = (xs - cx2) ** 2 + (ys - cy2) ** 2 <= r2**2
        for m, (cx, cy, extent) in enumerate(((cx1, cy1, r1), (cx2, cy2, r2))):
            # shading across the object (as lighting gives real objects) lets local
            # features tell its parts apart; a flat colour only marks its edges
            u = ((xs - cx) / extent)[masks[i, m]]
            v = ((ys - cy) / extent)[masks[i, m]]
            shade = torch.stack((0.25 * u, 0.25 * v, 0.25 * (u + v) / 2))
            images[i][:, masks[i, m]] = COLOURS[m][:, None] + shade
    return images.clamp(0, 1), masks


def frozen_random_backbone() -> nn.Module:
    net = nn.Sequential(
        nn.Conv2d(3, 32, 3, stride=2, padding=1), nn.ReLU(),
        nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(),
    )
    return net.requires_grad_(False).eval()


@pytest.mark.slow
def test_gap_pretraining_puts_groups_on_their_masks():
    gen = torch.Generator().manual_seed(0)
    train_images, train_masks = synthetic_scenes(256, gen)
    test_images, test_masks = synthetic_scenes(64, gen)
    backbone = frozen_random_backbone()
    with torch.no_grad():
        train_feats, test_feats = backbone(train_images), backbone(test_images)  # [N, 64, 16, 16]

    adapter = KeypointAdapter(64, num_keypoints=16, hidden_channels=256, learnable_temperature=True)
    loss_fn = GAPLoss()
    optim = torch.optim.Adam(adapter.parameters(), lr=3e-3)
    before = on_mask_fraction(adapter(test_feats).detach(), test_masks)
    for step in range(400):
        idx = torch.randint(0, 256, (32,), generator=gen)
        batch = TensorDict(keypoints=adapter(train_feats[idx]), masks=train_masks[idx], batch_size=[32])
        losses = loss_fn(batch)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        optim.zero_grad()
        total.backward()
        optim.step()

    with torch.no_grad():
        keypoints = adapter(test_feats)
    after = on_mask_fraction(keypoints, test_masks)
    spacing = min_pairwise_distance(keypoints, 2)
    print(f"on-mask fraction before {before.tolist()} after {after.tolist()}; min pairwise {spacing.tolist()}")
    # measured: before ~0.1, after 0.88 / 0.93 (see the issue note for why not all land
    # inside: the spread term fixes the mean distance, so outer keypoints sit on the rim)
    assert (before < 0.3).all(), before
    assert (after >= 0.8).all(), after
    assert (spacing > 0.1).all(), spacing  # groups spread (delta_min 0.15), not collapsed
