import pytest
import torch

from gap_rl.geometry import mask_moments, pixel_centres, to_pixels
from gap_rl.models.adapters import SpatialSoftmax


def test_pixel_centres_are_symmetric_cell_centres():
    assert torch.allclose(pixel_centres(4), torch.tensor([-0.75, -0.25, 0.25, 0.75]))
    assert torch.allclose(pixel_centres(1), torch.tensor([0.0]))


@pytest.mark.parametrize("h,w,scale", [(4, 4, 8), (6, 3, 5), (7, 7, 12)])
def test_one_hot_cell_and_its_pixels_mean_the_same_point(h, w, scale):
    """A one-hot activation in cell (i, j) of an h x w map and a mask covering exactly that
    cell's pixels in an (h*scale) x (w*scale) image give the same point."""
    softmax = SpatialSoftmax()
    for i in range(h):
        for j in range(w):
            logits = torch.full((1, 1, h, w), -1e4)
            logits[0, 0, i, j] = 1e4
            keypoint = softmax(logits)[0, 0]
            mask = torch.zeros(1, h * scale, w * scale, dtype=torch.bool)
            mask[0, i * scale : (i + 1) * scale, j * scale : (j + 1) * scale] = True
            centroid, area, valid = mask_moments(mask)
            assert valid.item()
            assert torch.allclose(keypoint, centroid[0], atol=1e-6), (i, j, keypoint, centroid)
            assert area.item() == pytest.approx(4.0 / (h * w))


def test_mask_moments_hand_computed_and_empty():
    masks = torch.zeros(2, 4, 4, dtype=torch.bool)
    masks[0, 0:2, 0:2] = True  # top-left quarter
    centroid, area, valid = mask_moments(masks)
    assert torch.allclose(centroid[0], torch.tensor([-0.5, -0.5]))
    assert area[0].item() == pytest.approx(1.0)
    assert valid.tolist() == [True, False]
    assert torch.isfinite(centroid).all() and area[1].item() == 0.0


def test_mask_moments_rejects_non_bool():
    with pytest.raises(TypeError, match="bool"):
        mask_moments(torch.zeros(1, 4, 4))


def test_to_pixels_maps_corner_cells():
    pts = torch.tensor([[-0.75, -0.75], [0.75, 0.75]])
    assert torch.allclose(to_pixels(pts, 4, 4), torch.tensor([[0.0, 0.0], [3.0, 3.0]]))
