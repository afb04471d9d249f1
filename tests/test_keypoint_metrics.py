import json
import math

import pytest
import torch

from gap_rl.keypoint_metrics import (
    collapse_fraction,
    keypoint_report,
    mask_sizes,
    min_pairwise_distance,
    on_mask_fraction,
    spread_ratio,
    target_spread,
    temporal_jitter,
)


def centre(i: int, n: int = 8) -> float:
    """Pixel-centre coordinate of cell i of n."""
    return (2 * i + 1) / n - 1


def halves(n_samples: int = 1) -> torch.Tensor:
    """[N, 2, 8, 8]: mask 0 = left half (cols 0-3), mask 1 = right half."""
    masks = torch.zeros(n_samples, 2, 8, 8, dtype=torch.bool)
    masks[:, 0, :, :4] = True
    masks[:, 1, :, 4:] = True
    return masks


def test_on_mask_fraction_counts_each_groups_own_mask():
    # K=4, two groups of 2. Group 0 both on the left half; group 1 one right, one left.
    kp = torch.tensor([[[centre(1), centre(2)], [centre(3), centre(5)],
                        [centre(6), centre(0)], [centre(2), centre(7)]]])
    assert on_mask_fraction(kp, halves()).tolist() == [1.0, 0.5]


def test_on_mask_fraction_skips_samples_with_empty_masks():
    masks = halves(2)
    masks[1, 1] = False  # entity 1 out of view in sample 1
    kp = torch.tensor([[centre(6), 0.0]] * 4).repeat(2, 1, 1)  # all on the right half
    # entity 0: all keypoints off its mask in both samples; entity 1: only sample 0 counts
    assert on_mask_fraction(kp, masks).tolist() == [0.0, 1.0]
    masks[:, 1] = False
    assert math.isnan(on_mask_fraction(kp, masks)[1])


def test_spread_ratio_against_hand_computed_target():
    masks = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    masks[0, 0, 2:6, 2:6] = True  # 16 of 64 pixels: area 16 * 4 / 64 = 1.0
    sigma_t, valid = target_spread(masks)
    expected_t = 0.8 * math.sqrt(1.0 / math.pi)  # 0.45135...
    assert sigma_t.item() == pytest.approx(expected_t) and valid.item()
    a = expected_t / 2  # four points at distance a from their mean -> sigma_p = a, ratio 0.5
    kp = torch.tensor([[[a, 0.0], [-a, 0.0], [0.0, a], [0.0, -a]]])
    assert spread_ratio(kp, masks).item() == pytest.approx(0.5)
    assert spread_ratio(2 * kp, masks).item() == pytest.approx(1.0)


def square(side: float, cx: float = 0.0, cy: float = 0.0) -> list[list[float]]:
    h = side / 2
    return [[cx - h, cy - h], [cx + h, cy - h], [cx - h, cy + h], [cx + h, cy + h]]


def test_collapse_fraction_and_min_pairwise_distance():
    # sample 0: group 0 a tight square (nearest neighbour 0.1 < 0.15), group 1 wide (0.5)
    # sample 1: both wide. Group 0 collapsed in 1 of 2 samples.
    kp = torch.tensor([square(0.1) + square(0.5), square(0.5) + square(0.5)])
    assert collapse_fraction(kp, 2).tolist() == [0.5, 0.0]
    assert min_pairwise_distance(kp, 2).tolist() == pytest.approx([0.3, 0.5])
    assert collapse_fraction(kp, 2, delta_min=0.6).tolist() == [1.0, 1.0]


def moving_square_masks(xs: list[int]) -> torch.Tensor:
    """[T, 1, 8, 8]: a 2x2 square whose left column is xs[t]."""
    masks = torch.zeros(len(xs), 1, 8, 8, dtype=torch.bool)
    for t, x in enumerate(xs):
        masks[t, 0, 3:5, x:x + 2] = True
    return masks


def test_temporal_jitter_rigid_static_and_flickering():
    masks = moving_square_masks([1, 2, 3])  # centroid moves +0.25 in x per frame
    base = torch.tensor(square(0.2, cx=centre(1) + 0.125, cy=0.0))
    rigid = torch.stack([base + torch.tensor([0.25 * t, 0.0]) for t in range(3)])
    out = temporal_jitter(rigid, masks)
    assert out["kp_motion"].item() == pytest.approx(0.25)
    assert out["centroid_motion"].item() == pytest.approx(0.25)
    assert out["motion_ratio"].item() == pytest.approx(1.0)
    assert out["jitter"].item() == pytest.approx(0.0, abs=1e-6)
    assert out["num_pairs"].item() == 2

    static = base.expand(3, 4, 2)
    out = temporal_jitter(static, masks)
    assert out["kp_motion"].item() == pytest.approx(0.0)
    assert out["jitter"].item() == pytest.approx(0.25)
    assert out["motion_ratio"].item() == pytest.approx(0.0)

    still = moving_square_masks([2, 2, 2])
    flicker = torch.stack([base + torch.tensor([0.1 * (-1) ** t, 0.0]) for t in range(3)])
    out = temporal_jitter(flicker, still)
    assert out["jitter"].item() == pytest.approx(0.2)
    assert out["centroid_motion"].item() == 0.0
    assert math.isnan(out["motion_ratio"].item())  # the entity never moves


def test_temporal_jitter_respects_episode_boundaries_and_visibility():
    masks = moving_square_masks([1, 2, 3, 4])
    kp = torch.zeros(4, 4, 2)
    kp[2:] += 0.5  # a jump exactly at the episode boundary
    out = temporal_jitter(kp, masks, episodes_index=[0, 0, 1, 1])
    assert out["num_pairs"].item() == 2
    assert out["kp_motion"].item() == pytest.approx(0.0)
    masks[1] = False  # entity out of view in frame 1: only pair (2, 3) is left
    out = temporal_jitter(kp, masks, episodes_index=[0, 0, 0, 0])
    assert out["num_pairs"].item() == 1
    with pytest.raises(ValueError, match="episodes_index"):
        temporal_jitter(kp, masks, episodes_index=[0, 0])


def test_report_is_plain_json_and_nan_free_with_empty_masks():
    n = 3
    masks = halves(n)
    masks[:, 1] = False  # the cube is never visible
    kp = torch.tensor(square(0.5, cx=centre(1)) + square(0.05, cx=centre(6))).expand(n, 8, 2).clone()
    report = keypoint_report({"agentview": kp}, {"agentview": masks}, {"agentview": ["robot", "cube"]})
    text = json.dumps(report, allow_nan=False)  # raises on NaN / inf
    cam = json.loads(text)["cameras"]["agentview"]
    assert cam["num_samples"] == n and cam["num_keypoints"] == 8 and cam["keypoints_per_entity"] == 4
    robot, cube = cam["entities"]["robot"], cam["entities"]["cube"]
    assert robot["visible_fraction"] == 1.0 and robot["num_visible"] == n and robot["num_pairs"] == n - 1
    assert robot["on_mask"] == 1.0
    # group mean (centre(1), 0) = (-0.625, 0) vs left-half centroid (-0.5, 0)
    assert robot["center_error"] == pytest.approx(0.125)
    assert robot["gap_center"] == pytest.approx(0.125 ** 2)
    assert robot["sigma_p"] == pytest.approx(0.25 * math.sqrt(2))
    assert robot["sigma_target"] == pytest.approx(0.8 * math.sqrt(2.0 / math.pi))  # half image: area 2
    assert robot["jitter"] == pytest.approx(0.0) and robot["collapse_fraction"] == 0.0
    for key in ("on_mask", "spread_ratio", "center_error", "jitter", "motion_ratio", "sigma_target"):
        assert cube[key] is None, key
    assert cube["visible_fraction"] == 0.0 and cube["num_pairs"] == 0
    assert cube["collapse_fraction"] == 1.0  # keypoints collapse whether or not the entity is visible
    assert cam["mean"]["on_mask"] == 1.0  # entities without a value are left out of the mean
    assert report["config"] == {"delta_min": 0.15, "spread_scale": 0.8}


def test_report_input_errors_name_the_problem():
    kp = torch.zeros(2, 6, 2)
    with pytest.raises(ValueError, match="6 keypoints cannot be split into 4"):
        keypoint_report({"wrist": kp}, {"wrist": torch.zeros(2, 4, 8, 8, dtype=torch.bool)})
    with pytest.raises(KeyError, match="wrist"):
        keypoint_report({"wrist": kp}, {"agentview": torch.zeros(2, 2, 8, 8, dtype=torch.bool)})
    with pytest.raises(ValueError, match="entity names"):
        keypoint_report({"wrist": kp}, {"wrist": torch.zeros(2, 2, 8, 8, dtype=torch.bool)}, {"wrist": ["robot"]})


def test_single_keypoint_groups_report_no_collapse_values():
    masks = halves(2)
    kp = torch.tensor([[[centre(1), 0.0], [centre(6), 0.0]]]).expand(2, 2, 2)
    cam = keypoint_report({"a": kp}, {"a": masks})["cameras"]["a"]
    assert cam["entities"]["entity0"]["min_pairwise_distance"] is None
    assert cam["entities"]["entity1"]["on_mask"] == 1.0


def test_mask_sizes_are_medians_over_the_samples_where_an_entity_is_visible():
    masks = torch.zeros(3, 2, 84, 84, dtype=torch.bool)
    masks[0, 0, :10, :10] = True  # 100 px
    masks[1, 0, :2, :2] = True  # 4 px
    masks[2, 0, :5, :5] = True  # 25 px: the median
    masks[0, 1, :42] = True  # entity 1 only in sample 0: half the image
    sizes = mask_sizes(masks, spread_scale=0.5)
    assert sizes["visible_fraction"].tolist() == pytest.approx([1.0, 1 / 3])
    assert sizes["pixels"].tolist() == [25.0, 84 * 42]
    radius = math.sqrt(25 * 4 / 84**2 / math.pi)  # a 5 x 5 px square in the 2-wide image plane
    assert sizes["equivalent_radius"].tolist() == pytest.approx([radius, math.sqrt(2 / math.pi)], rel=1e-5)
    assert sizes["spread_target"].tolist() == pytest.approx([0.5 * radius, 0.5 * math.sqrt(2 / math.pi)], rel=1e-5)
    masks[:, 1] = False
    assert math.isnan(mask_sizes(masks)["pixels"][1]) and mask_sizes(masks)["visible_fraction"][1] == 0
