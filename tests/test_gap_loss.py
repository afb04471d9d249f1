import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from gap_rl.models.adapters import KeypointAdapter
from gap_rl.objectives import GAPLoss


def square(cx, cy, half):
    """Four keypoints on the corners of an axis-aligned square."""
    return torch.tensor([[cx - half, cy - half], [cx + half, cy - half], [cx - half, cy + half], [cx + half, cy + half]])


def top_left_quarter_mask():
    # 4x4 image, pixels (rows 0-1, cols 0-1): centroid (-0.5, -0.5), area 4 * 4 / 16 = 1
    m = torch.zeros(1, 4, 4, dtype=torch.bool)
    m[0, :2, :2] = True
    return m


def td(keypoints, masks):
    return TensorDict(keypoints=keypoints, masks=masks, batch_size=[keypoints.shape[0]])


def test_hand_computed_terms_and_weights():
    kp = square(-0.4, -0.5, 0.05)[None]  # mean off the centroid by 0.1 in x; corners 0.1 apart
    out = GAPLoss()(td(kp, top_left_quarter_mask()[None]))
    sigma_p = math.sqrt(2) * 0.05
    sigma_t = 0.8 * math.sqrt(1.0 / math.pi)
    assert out["center"].item() == pytest.approx(0.01, abs=1e-6)
    assert out["spread"].item() == pytest.approx((sigma_p - sigma_t) ** 2, rel=1e-5)
    assert out["div"].item() == pytest.approx((0.15 - 0.1) ** 2, rel=1e-4)
    assert out["loss_center"].item() == pytest.approx(0.3 * 0.01, rel=1e-4)
    assert out["loss_spread"].item() == pytest.approx(0.5 * (sigma_p - sigma_t) ** 2, rel=1e-5)
    assert out["loss_div"].item() == pytest.approx(2.0 * 0.0025, rel=1e-4)
    assert out["num_valid"].item() == 1


def test_div_hinge_is_zero_beyond_margin():
    kp = square(-0.5, -0.5, 0.1)[None]  # neighbours 0.2 apart > delta_min 0.15
    out = GAPLoss()(td(kp, top_left_quarter_mask()[None]))
    assert out["div"].item() == 0.0
    assert out["center"].item() == pytest.approx(0.0, abs=1e-12)


def test_groups_follow_their_masks_in_order():
    """Group 0 (first K/M keypoints) is scored against mask 0, group 1 against mask 1."""
    masks = torch.zeros(1, 2, 4, 4, dtype=torch.bool)
    masks[0, 0, :2, :2] = True  # centroid (-0.5, -0.5)
    masks[0, 1, 2:, 2:] = True  # centroid (0.5, 0.5)
    right = torch.cat([square(-0.5, -0.5, 0.2), square(0.5, 0.5, 0.2)])[None]
    swapped = torch.cat([square(0.5, 0.5, 0.2), square(-0.5, -0.5, 0.2)])[None]
    loss = GAPLoss()
    assert loss(td(right, masks))["center"].item() == pytest.approx(0.0, abs=1e-12)
    assert loss(td(swapped, masks))["center"].item() == pytest.approx(2.0, rel=1e-5)


def test_empty_mask_is_skipped_not_averaged_in():
    kp = torch.stack([square(-0.4, -0.5, 0.05), square(0.9, 0.9, 0.0)])
    masks = torch.stack([top_left_quarter_mask(), torch.zeros(1, 4, 4, dtype=torch.bool)])
    both = GAPLoss()(td(kp, masks))
    alone = GAPLoss()(td(kp[:1], masks[:1]))
    for key in ("center", "spread", "div"):
        assert both[key].item() == pytest.approx(alone[key].item(), rel=1e-6)
    assert both["num_valid"].item() == 1


def test_all_empty_batch_gives_finite_zero_losses_and_gradients():
    kp = torch.zeros(3, 4, 2, requires_grad=True)  # coincident keypoints, worst case for norms
    masks = torch.zeros(3, 2, 8, 8, dtype=torch.bool)
    out = GAPLoss()(td(kp, masks))
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    assert total.item() == 0.0
    total.backward()
    assert torch.isfinite(kp.grad).all()


def test_coincident_keypoints_on_valid_mask_have_finite_gradients():
    kp = torch.full((1, 4, 2), -0.5, requires_grad=True)
    out = GAPLoss()(td(kp, top_left_quarter_mask()[None]))
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert torch.isfinite(kp.grad).all()
    assert out["div"].item() == pytest.approx(0.15**2, rel=1e-4)


def test_terms_can_be_switched_off():
    kp = square(-0.4, -0.5, 0.05)[None]
    out = GAPLoss(terms=("center", "div"))(td(kp, top_left_quarter_mask()[None]))
    assert set(k for k in out.keys() if k.startswith("loss_")) == {"loss_center", "loss_div"}
    assert out["spread"].item() > 0  # still reported as a diagnostic
    with pytest.raises(ValueError, match="unknown GAP terms"):
        GAPLoss(terms=("centre",))


def test_bad_inputs_name_the_key():
    loss = GAPLoss()
    with pytest.raises(ValueError, match="cannot be split into 3"):
        loss(td(torch.zeros(1, 4, 2), torch.ones(1, 3, 4, 4, dtype=torch.bool)))
    with pytest.raises(TypeError, match="'masks' must be bool"):
        loss(td(torch.zeros(1, 4, 2), torch.ones(1, 1, 4, 4)))
    with pytest.raises(ValueError, match="does not match"):
        loss(TensorDict(keypoints=torch.zeros(2, 4, 2), masks=torch.ones(2, 1, 1, 4, 4, dtype=torch.bool), batch_size=[2]))
    with pytest.raises(KeyError, match="no entry 'keypoints'"):
        loss(TensorDict(masks=torch.ones(1, 1, 4, 4, dtype=torch.bool), batch_size=[1]))


def test_two_cameras_pool_all_valid_triples_and_set_keys():
    kp_a = square(-0.4, -0.5, 0.05)[None]  # center 0.01
    kp_b = square(-0.3, -0.5, 0.05)[None]  # center 0.04
    mask = top_left_quarter_mask()[None]
    data = TensorDict(
        {"agentview": {"kp": kp_a, "m": mask}, "wrist": {"kp": kp_b, "m": mask}}, batch_size=[1]
    )
    loss = GAPLoss(cameras=["agentview", "wrist"])
    loss.set_keys(keypoints="kp", masks="m")
    assert loss.in_keys == [("agentview", "kp"), ("agentview", "m"), ("wrist", "kp"), ("wrist", "m")]
    out = loss(data)
    assert out["center"].item() == pytest.approx(0.025, rel=1e-4)
    assert out["num_valid"].item() == 2


def test_gradients_reach_the_adapter_through_the_loss():
    adapter = KeypointAdapter(8, num_keypoints=4, hidden_channels=6)
    module = TensorDictModule(adapter, in_keys=["features"], out_keys=["keypoints"])
    loss = GAPLoss(module)
    assert set(loss.parameters()) == set(adapter.parameters())
    data = TensorDict(
        features=torch.randn(2, 8, 5, 5),
        masks=top_left_quarter_mask().expand(2, 1, 4, 4).clone(),
        batch_size=[2],
    )
    out = loss(data)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    grad = adapter.conv[0].weight.grad
    assert grad is not None and grad.abs().sum() > 0


def horizontal_bar_mask():
    # 8x8 image, rows 3-4 all across: a bar along x through the centre, centroid (0, 0)
    m = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    m[0, 0, 3:5, :] = True
    return m


def test_cover_is_the_two_sided_chamfer_to_the_mask_pixels():
    loss = GAPLoss(terms=("cover",))
    centres = torch.tensor([[-0.75, -0.75], [-0.25, -0.75], [-0.75, -0.25], [-0.25, -0.25]])  # the 4 mask pixels
    on_every_pixel = loss(td(centres[None], top_left_quarter_mask()[None]))
    assert on_every_pixel["cover"].item() == pytest.approx(0.0, abs=1e-9)
    # all four on one pixel: on the mask, but the other pixels are 0.5, 0.5 and 0.5 * sqrt(2) away
    one_corner = loss(td(centres[:1].expand(4, 2)[None], top_left_quarter_mask()[None]))
    assert one_corner["cover"].item() == pytest.approx((0 + 0.25 + 0.25 + 0.5) / 4, rel=1e-5)
    # moved down by 1.0: two keypoints 0.5 below the mask and two 1.0 below, and each mask
    # row as far from its nearest keypoint: (0.25 + 1.0) / 2 both ways
    shifted = loss(td((centres + torch.tensor([0.0, 1.0]))[None], top_left_quarter_mask()[None]))
    assert shifted["cover"].item() == pytest.approx(1.25, rel=1e-5)


def test_cover_tells_an_object_from_its_rotated_copy_where_the_paper_terms_do_not():
    along = torch.tensor([[-0.6, 0.0], [-0.2, 0.0], [0.2, 0.0], [0.6, 0.0]])[None]
    across = along.flip(-1)  # the same keypoints turned 90 degrees about the centroid
    loss = GAPLoss(terms=("center", "spread", "div", "cover"))
    a, b = loss(td(along, horizontal_bar_mask())), loss(td(across, horizontal_bar_mask()))
    for name in ("center", "spread", "div"):
        assert a[name].item() == pytest.approx(b[name].item(), abs=1e-9)
    assert a["cover"].item() < 0.25 * b["cover"].item()


def test_cover_descent_spreads_the_keypoints_over_the_mask():
    from gap_rl.keypoint_metrics import on_mask_fraction

    kp = torch.tensor([[[0.5, 0.6], [0.55, 0.6], [0.6, 0.65], [0.5, 0.7]]], requires_grad=True)  # below the bar
    loss = GAPLoss(terms=("cover",))
    opt = torch.optim.SGD([kp], lr=0.5)
    for _ in range(300):
        opt.zero_grad()
        loss(td(kp, horizontal_bar_mask()))["loss_cover"].backward()
        opt.step()
    final = kp.detach()
    assert on_mask_fraction(final, horizontal_bar_mask()).item() == 1.0
    assert final[0, :, 0].min() < -0.3 and final[0, :, 0].max() > 0.3  # out to both ends of the bar


def test_cover_is_off_unless_asked_for_and_weighted_when_it_is():
    kp, masks = square(-0.4, -0.5, 0.05)[None], top_left_quarter_mask()[None]
    paper = GAPLoss()(td(kp, masks))
    assert "loss_cover" not in paper.keys() and "cover" not in paper.keys()  # not even computed
    unit = GAPLoss(terms=("center", "spread", "div", "cover"))(td(kp, masks))
    heavier = GAPLoss(terms=("center", "spread", "div", "cover"), lambda_cover=2.5)(td(kp, masks))
    assert unit["cover"].item() > 0
    assert heavier["loss_cover"].item() == pytest.approx(2.5 * unit["cover"].item(), rel=1e-6)
    for name in ("center", "spread", "div"):
        assert unit[f"loss_{name}"].item() == paper[f"loss_{name}"].item()
    empty = GAPLoss(terms=("cover",))(td(kp.requires_grad_(), torch.zeros_like(masks)))
    empty["loss_cover"].backward()
    assert empty["loss_cover"].item() == 0.0 and torch.isfinite(kp.grad).all()


def test_cover_in_chunks_is_the_cover_in_one_piece(monkeypatch):
    from gap_rl.objectives import gap

    gen = torch.Generator().manual_seed(0)
    kp = torch.rand(7, 4, 2, generator=gen) * 2 - 1
    masks = torch.rand(7, 2, 8, 8, generator=gen) > 0.7
    masks[3] = False  # one sample with both masks empty
    whole, _ = gap.gap_terms(kp, masks, delta_min=0.15, spread_scale=0.8)
    largest = int(masks.flatten(-2).sum(-1).max())
    monkeypatch.setattr(gap, "_COVER_CHUNK", 3 * 2 * 2 * largest)  # three samples a chunk: 3 + 3 + 1
    calls = []
    monkeypatch.setattr(gap.torch, "argsort", lambda *a, **k: calls.append(1) or torch.sort(*a, **k).indices)
    chunked, _ = gap.gap_terms(kp, masks, delta_min=0.15, spread_scale=0.8)
    assert len(calls) == 3
    torch.testing.assert_close(chunked["cover"], whole["cover"])
    assert (whole["cover"][3] == 0).all() and (whole["cover"] > 0).sum() >= 10


def test_cover_matches_a_pixel_by_pixel_reference():
    gen = torch.Generator().manual_seed(1)
    kp = torch.rand(5, 6, 2, generator=gen) * 2 - 1
    masks = torch.rand(5, 2, 6, 9, generator=gen) > 0.6  # two groups of 3; masks of different sizes
    from gap_rl.objectives.gap import gap_terms

    got, _ = gap_terms(kp, masks, delta_min=0.15, spread_scale=0.8)
    for n in range(5):
        for m in range(2):
            rows, cols = torch.nonzero(masks[n, m], as_tuple=True)
            pixels = torch.stack(((2 * cols + 1) / 9 - 1, (2 * rows + 1) / 6 - 1), dim=-1).float()
            group = kp[n, 3 * m:3 * m + 3]
            d2 = ((group[:, None] - pixels[None]) ** 2).sum(-1)  # [3, P]
            want = d2.min(1).values.mean() + d2.min(0).values.mean() if len(pixels) else torch.tensor(0.0)
            assert got["cover"][n, m].item() == pytest.approx(want.item(), rel=1e-5, abs=1e-7)
