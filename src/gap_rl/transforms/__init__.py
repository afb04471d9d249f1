"""TorchRL transforms of the GAP pipeline."""

from gap_rl.transforms.vfm_encoder import VFMEncoder

__all__ = ["VFMEncoder"]
