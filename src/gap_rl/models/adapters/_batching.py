from __future__ import annotations

import torch


def flatten_leading(x: torch.Tensor, trailing: int) -> tuple[torch.Tensor, torch.Size]:
    """Fold every dim before the last ``trailing`` ones into one batch dim."""
    if x.dim() < trailing:
        raise ValueError(f"expected at least {trailing} dims, got shape {tuple(x.shape)}")
    lead = x.shape[: x.dim() - trailing]
    return x.reshape(-1, *x.shape[x.dim() - trailing :]), lead
