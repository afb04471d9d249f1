"""Diffusion Policy over per-camera observation embeddings."""

from gap_rl.policy.model import DiffusionPolicy, EndToEndEncoder, ObservationEncoder, build_diffusion_policy
from gap_rl.policy.normalizer import MinMaxNormalizer

__all__ = ["DiffusionPolicy", "EndToEndEncoder", "MinMaxNormalizer", "ObservationEncoder", "build_diffusion_policy"]
