"""Conditional 1-D temporal U-Net, the denoiser of Diffusion Policy.

Actions ``[B, T, A]`` are convolved along time. Every residual block is modulated by
FiLM (a per-channel scale and shift) computed from the diffusion-step embedding joined
with the observation embedding.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class TemporalConv1d(nn.Conv1d):
    """``nn.Conv1d`` (same parameters, same state-dict keys) computed as one matrix product
    over unfolded windows on CPU.

    The U-Net convolves sequences of 16 steps or fewer; for those, oneDNN's convolution
    backward on CPU runs at about a third of the machine's matmul rate, and the im2col
    matrix of a 16-step window is small. On other devices the library convolution is used.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type != "cpu" or self.groups != 1 or self.dilation[0] != 1 or self.padding_mode != "zeros"
                or isinstance(self.padding, str)):
            return super().forward(x)
        (k,), (stride,), (pad,) = self.kernel_size, self.stride, self.padding
        if pad:
            x = F.pad(x, (pad, pad))
        windows = x.unfold(2, k, stride)  # [B, C_in, T_out, k]
        batch, cin, steps, _ = windows.shape
        cols = windows.permute(0, 2, 1, 3).reshape(batch, steps, cin * k)
        out = torch.matmul(cols, self.weight.reshape(self.out_channels, cin * k).t())
        if self.bias is not None:
            out = out + self.bias
        return out.transpose(1, 2)


class StepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step followed by a small MLP."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"step embedding dim must be even, got {dim}")
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, step: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=step.device) / (half - 1))
        angles = step.float()[:, None] * freqs[None]
        return self.mlp(torch.cat((angles.sin(), angles.cos()), dim=-1))


def _conv_norm_act(cin: int, cout: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(TemporalConv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(groups, cout), nn.Mish())


class FiLMResidualBlock(nn.Module):
    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.first = _conv_norm_act(cin, cout, kernel, groups)
        self.second = _conv_norm_act(cout, cout, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = TemporalConv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def modulation(self, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """FiLM (scale, shift), each ``[B, cout, 1]``, from the conditioning ``[B, cond_dim]``."""
        scale, shift = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        return scale, shift

    def forward(self, x: torch.Tensor, modulation: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        scale, shift = modulation
        h = self.second(self.first(x) * scale + shift)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """``(noisy actions [B, T, A], step [B], obs embedding [B, C]) -> noise estimate [B, T, A]``.

    ``down_dims`` sets the channel width of each level; every level but the last halves
    T, so T must be divisible by ``2 ** (len(down_dims) - 1)``.
    """

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        down_dims=(256, 512, 1024),
        step_embed_dim: int = 256,
        kernel_size: int = 5,
        groups: int = 8,
    ):
        super().__init__()
        self.action_dim = action_dim
        self.levels = len(down_dims)
        self.step_embedding = StepEmbedding(step_embed_dim)
        film_dim = step_embed_dim + cond_dim
        widths = (action_dim, *down_dims)
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(zip(widths[:-1], widths[1:])):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([
                FiLMResidualBlock(cin, cout, film_dim, kernel_size, groups),
                FiLMResidualBlock(cout, cout, film_dim, kernel_size, groups),
                nn.Identity() if last else TemporalConv1d(cout, cout, 3, stride=2, padding=1),
            ]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([
            FiLMResidualBlock(mid, mid, film_dim, kernel_size, groups),
            FiLMResidualBlock(mid, mid, film_dim, kernel_size, groups),
        ])
        self.up = nn.ModuleList()
        for cout, cin in zip(reversed(down_dims[:-1]), reversed(down_dims[1:])):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock(2 * cin, cout, film_dim, kernel_size, groups),
                FiLMResidualBlock(cout, cout, film_dim, kernel_size, groups),
                nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1),
            ]))
        self.head = nn.Sequential(
            _conv_norm_act(down_dims[0], down_dims[0], kernel_size, groups),
            TemporalConv1d(down_dims[0], action_dim, 1),
        )

    def _film_blocks(self) -> list[FiLMResidualBlock]:
        """The residual blocks in the order :meth:`forward` runs them."""
        blocks = [blk for level in self.down for blk in level[:2]]
        blocks += list(self.mid)
        return blocks + [blk for level in self.up for blk in level[:2]]

    def modulations(self, step: torch.Tensor, cond: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's FiLM (scale, shift) for diffusion steps ``[B]`` and conditioning ``[B, C]``.

        They depend on the step and the observation only, so a sampler can compute them
        for all its denoising steps in one batched pass (see :func:`select_modulations`)
        instead of once per step: that pass reads the FiLM weights once.
        """
        film = torch.cat((self.step_embedding(step), cond), dim=-1)
        return [blk.modulation(film) for blk in self._film_blocks()]

    def forward(self, sample: torch.Tensor, step: torch.Tensor, cond: torch.Tensor,
                modulations: list[tuple[torch.Tensor, torch.Tensor]] | None = None) -> torch.Tensor:
        """Noise estimate; ``modulations`` (from :meth:`modulations`) replaces ``step``/``cond`` if given."""
        if sample.dim() != 3 or sample.shape[-1] != self.action_dim:
            raise ValueError(f"expected noisy actions [B, T, {self.action_dim}], got {tuple(sample.shape)}")
        horizon = sample.shape[1]
        if horizon % (2 ** (self.levels - 1)):
            raise ValueError(f"horizon {horizon} must be divisible by {2 ** (self.levels - 1)}")
        if modulations is None:
            if step.dim() == 0:
                step = step.expand(sample.shape[0])
            modulations = self.modulations(step, cond)
        mods = iter(modulations)
        x = sample.transpose(1, 2)
        skips = []
        for block_a, block_b, downsample in self.down:
            x = block_b(block_a(x, next(mods)), next(mods))
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, next(mods))
        for block_a, block_b, upsample in self.up:
            x = torch.cat((x, skips.pop()), dim=1)
            x = upsample(block_b(block_a(x, next(mods)), next(mods)))
        return self.head(x).transpose(1, 2)


def select_modulations(modulations: list[tuple[torch.Tensor, torch.Tensor]], index: int, batch: int
                       ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """The ``index``-th block of ``batch`` rows of modulations computed for several steps at once."""
    rows = slice(index * batch, (index + 1) * batch)
    return [(scale[rows], shift[rows]) for scale, shift in modulations]
