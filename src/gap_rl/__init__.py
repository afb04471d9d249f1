"""gap_rl: Geometric Anchor Pre-training for few-demo visuomotor imitation, on TorchRL."""

__version__ = "0.1.0"
