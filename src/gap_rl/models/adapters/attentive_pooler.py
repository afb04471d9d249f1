from __future__ import annotations

import torch
from torch import nn

from gap_rl.models.adapters._batching import flatten_leading


def sincos_position_embedding(h: int, w: int, dim: int, device=None) -> torch.Tensor:
    """Fixed 2-D sine-cosine embedding of the h x w cells, ``[h * w, dim]``."""
    if dim % 4 != 0:
        raise ValueError(f"position embedding needs dim divisible by 4, got {dim}")
    quarter = dim // 4
    freqs = 1.0 / (10000 ** (torch.arange(quarter, device=device, dtype=torch.float32) / quarter))
    ys, xs = torch.meshgrid(
        torch.arange(h, device=device, dtype=torch.float32),
        torch.arange(w, device=device, dtype=torch.float32),
        indexing="ij",
    )
    ax = xs.flatten()[:, None] * freqs
    ay = ys.flatten()[:, None] * freqs
    return torch.cat((ax.sin(), ax.cos(), ay.sin(), ay.cos()), dim=1)


class AttentivePooler(nn.Module):
    """AFA-style attentive pooling: learned queries cross-attend over the feature map's cells.

    ``[..., C, h, w] -> [..., num_queries * out_dim]``. Cells carry a fixed sine-cosine
    position embedding so the pooled vector can keep some location information. With
    C=768, 8 heads, one query and out_dim=768 it has about 3M parameters.
    """

    def __init__(
        self,
        in_channels: int,
        num_queries: int = 1,
        num_heads: int = 8,
        out_dim: int = 768,
        position_embedding: bool = True,
    ):
        super().__init__()
        if in_channels % num_heads != 0:
            raise ValueError(f"in_channels ({in_channels}) must be divisible by num_heads ({num_heads})")
        self.in_channels = in_channels
        self.position_embedding = position_embedding
        self.queries = nn.Parameter(torch.randn(num_queries, in_channels) * 0.02)
        self.norm_tokens = nn.LayerNorm(in_channels)
        self.attention = nn.MultiheadAttention(in_channels, num_heads, batch_first=True)
        self.norm_out = nn.LayerNorm(in_channels)
        self.proj = nn.Linear(in_channels, out_dim)
        self.flat_dim = num_queries * out_dim

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        flat, lead = flatten_leading(features, 3)
        if flat.shape[1] != self.in_channels:
            raise ValueError(
                f"AttentivePooler built for {self.in_channels} channels, got {tuple(features.shape)}"
            )
        _, _, h, w = flat.shape
        tokens = flat.flatten(2).transpose(1, 2)
        if self.position_embedding:
            tokens = tokens + sincos_position_embedding(h, w, self.in_channels, flat.device).to(tokens.dtype)
        tokens = self.norm_tokens(tokens)
        queries = self.queries.unsqueeze(0).expand(flat.shape[0], -1, -1)
        pooled, _ = self.attention(queries, tokens, tokens, need_weights=False)
        out = self.proj(self.norm_out(pooled + queries))
        return out.reshape(*lead, -1)
