"""TorchRL transforms of the GAP pipeline: frozen-backbone features, per-camera
adapters (keypoints or pooled vectors) and the cameras' keypoints joined in order."""

from gap_rl.transforms.keypoints import CatKeypoints, KeypointEncoder, adapter_modules, apply_adapters, cat_cameras
from gap_rl.transforms.vfm_encoder import VFMEncoder

__all__ = ["CatKeypoints", "KeypointEncoder", "VFMEncoder", "adapter_modules", "apply_adapters", "cat_cameras"]
