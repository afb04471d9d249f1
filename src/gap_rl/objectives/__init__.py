"""Training objectives as TorchRL loss modules."""

from gap_rl.objectives.diffusion import DiffusionPolicyLoss
from gap_rl.objectives.gap import GAP_TERMS, PAPER_TERMS, GAPLoss

__all__ = ["GAP_TERMS", "PAPER_TERMS", "DiffusionPolicyLoss", "GAPLoss"]
