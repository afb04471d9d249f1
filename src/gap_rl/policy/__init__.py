"""Diffusion Policy over per-camera observation embeddings."""

from gap_rl.policy.model import DiffusionPolicy, ObservationEncoder
from gap_rl.policy.normalizer import MinMaxNormalizer

__all__ = ["DiffusionPolicy", "MinMaxNormalizer", "ObservationEncoder"]
