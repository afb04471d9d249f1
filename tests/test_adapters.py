import pytest
import torch

from gap_rl.models.adapters import AttentivePooler, GlobalAvgPool, KeypointAdapter, SpatialSoftmax


def n_params(module):
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def test_spatial_softmax_uniform_is_image_centre_and_temperature_learns():
    ss = SpatialSoftmax(learnable_temperature=True)
    out = ss(torch.zeros(2, 5, 6, 7))
    assert out.shape == (2, 5, 2)
    assert torch.allclose(out, torch.zeros_like(out), atol=1e-6)
    logits = torch.randn(2, 3, 4, 4)
    ss(logits).sum().backward()
    assert ss.log_temperature.grad is not None and ss.log_temperature.grad.abs() > 0


def test_spatial_softmax_rejects_bad_input():
    with pytest.raises(ValueError, match="temperature"):
        SpatialSoftmax(temperature=0)
    with pytest.raises(ValueError, match=r"\[\.\.\., K, h, w\]"):
        SpatialSoftmax()(torch.zeros(4, 4))


def test_keypoint_adapter_shapes_and_range():
    adapter = KeypointAdapter(32, num_keypoints=16, hidden_channels=8)
    kp = adapter(torch.randn(3, 2, 32, 5, 6))  # leading [B, T]
    assert kp.shape == (3, 2, 16, 2)
    assert kp.abs().max() <= 1.0
    assert adapter.flat_dim == 32
    with pytest.raises(ValueError, match="32 channels"):
        adapter(torch.randn(1, 16, 5, 6))


def test_parameter_counts_at_vc1_width():
    """Paper: GAP adapter about 2M, AFA about 3M trainable parameters (C=768)."""
    kp = KeypointAdapter(768)
    afa = AttentivePooler(768)
    assert 1.5e6 < n_params(kp) < 2.5e6, n_params(kp)
    assert 2.5e6 < n_params(afa) < 3.5e6, n_params(afa)


def test_poolers_output_vectors_with_leading_dims():
    afa = AttentivePooler(64, num_queries=2, num_heads=4, out_dim=10)
    gap = GlobalAvgPool(64, out_dim=12)
    feats = torch.randn(4, 2, 64, 3, 5)
    assert afa(feats).shape == (4, 2, 20) and afa.flat_dim == 20
    assert gap(feats).shape == (4, 2, 12) and gap.flat_dim == 12


def test_attentive_pooler_sees_position():
    """With the position embedding, moving a feature changes the pooled vector."""
    afa = AttentivePooler(16, num_heads=2, out_dim=8)
    a = torch.zeros(1, 16, 4, 4)
    b = torch.zeros(1, 16, 4, 4)
    feature = torch.randn(16)
    a[0, :, 0, 0] = feature
    b[0, :, 3, 3] = feature
    assert not torch.allclose(afa(a), afa(b))
