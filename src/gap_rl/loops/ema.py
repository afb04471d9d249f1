from __future__ import annotations

import copy

import torch
from torch import nn


class EMA(nn.Module):
    """Exponential moving average of a module's parameters and buffers.

    The decay warms up as ``min(max_decay, (1 + n) / (10 + n))`` so early averages are
    not dominated by the random initialisation.
    """

    def __init__(self, module: nn.Module, max_decay: float = 0.999):
        super().__init__()
        self.averaged = copy.deepcopy(module).requires_grad_(False).eval()
        self.max_decay = max_decay
        # a host counter: reading it each update costs no device sync
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64, device="cpu"))

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        n = int(self.updates)
        decay = min(self.max_decay, (1 + n) / (10 + n))
        for avg, cur in zip(self.averaged.parameters(), module.parameters()):
            avg.lerp_(cur.detach(), 1 - decay)
        for avg, cur in zip(self.averaged.buffers(), module.buffers()):
            avg.copy_(cur)
        self.updates += 1
