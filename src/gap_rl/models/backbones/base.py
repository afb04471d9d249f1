from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from gap_rl.devices import autocast_context
from gap_rl.models.backbones.weights import checkpoint_file

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def images_from_pixels(pixels: torch.Tensor, *, where: object = "images") -> torch.Tensor:
    """The one pixel -> backbone-input conversion: uint8 ``[..., H, W, 3]`` (as envs and
    demo files store frames) becomes float ``[..., 3, H, W]`` in [0, 1]; float images
    already ``[..., 3, H, W]`` pass through. Every path that feeds a backbone (the env
    transform, the feature cache, the keypoint predictor, the end-to-end encoder) calls
    this, so training and evaluation features cannot diverge. ``where`` names the input
    in errors."""
    if pixels.dtype == torch.uint8:
        if pixels.dim() < 3 or pixels.shape[-1] != 3:
            raise ValueError(f"uint8 images at {where!r} must be [..., H, W, 3], got {tuple(pixels.shape)}")
        return pixels.movedim(-1, -3).float().div_(255)
    if not pixels.is_floating_point() or pixels.dim() < 3 or pixels.shape[-3] != 3:
        raise ValueError(f"images at {where!r} must be uint8 [..., H, W, 3] or float [..., 3, H, W], "
                         f"got {pixels.dtype} {tuple(pixels.shape)}")
    return pixels


NORMS = ("batch", "group")


def check_norm(norm: str) -> str:
    if norm not in NORMS:
        raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")
    return norm


def apply_norm(net: nn.Module, norm: str, *, groups: int = 16) -> None:
    """``norm="group"`` replaces every BatchNorm of ``net`` with a GroupNorm (in place).

    Diffusion Policy's end-to-end encoders use GroupNorm, which trains on small batches
    and keeps the EMA copy meaningful; ``"batch"`` leaves ``net`` as it is. The GroupNorm
    starts from the BatchNorm's affine weights and has ``gcd(groups, channels)`` groups: 16
    for every ResNet layer, 8 for Lite0's 24- and 40-channel layers.
    A norm that also applies an activation (timm's ``BatchNormAct2d``) becomes the
    GroupNorm followed by that norm's dropout and activation, so no activation is lost.
    """
    if check_norm(norm) == "group":
        _batchnorm_to_groupnorm(net, groups)


def _batchnorm_to_groupnorm(module: nn.Module, groups: int) -> None:
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            gn = nn.GroupNorm(math.gcd(groups, child.num_features), child.num_features, affine=True)
            with torch.no_grad():
                gn.weight.copy_(child.weight)
                gn.bias.copy_(child.bias)
            after = [m for m in (getattr(child, "drop", None), getattr(child, "act", None))
                     if m is not None and not isinstance(m, nn.Identity)]
            setattr(module, name, nn.Sequential(gn, *after) if after else gn)
        else:
            _batchnorm_to_groupnorm(child, groups)


class Backbone(nn.Module):
    """A vision backbone that maps images to a spatial feature map.

    ``forward`` takes float images ``[..., 3, H, W]`` in [0, 1] and returns features
    ``[..., C, h, w]``. It resizes to ``input_size`` and normalises as the backbone's
    pretraining did. A frozen backbone stays in eval mode with no gradients whatever
    ``train()`` is called with. ``provenance`` records where its weights came from.
    ``autocast = "bf16"`` runs the network (not the preprocessing) under bf16 autocast
    on the input's device and returns fp32 features; it changes the features, so the
    factory records it with the backbone's settings (hence in the feature-cache key).
    """

    out_channels: int
    has_batchnorm = False  # True: takes ``norm`` (see :func:`apply_norm`), as end-to-end training asks
    family = "backbone"  # the family's name in errors
    variants: Mapping = {}  # variant -> (architecture, OfficialCheckpoint); the family's own table

    def __init__(
        self,
        *,
        input_size: int,
        mean=IMAGENET_MEAN,
        std=IMAGENET_STD,
        frozen: bool = True,
    ):
        super().__init__()
        self.input_size = input_size
        self.frozen = frozen
        self.register_buffer("mean", torch.tensor(mean).view(3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(3, 1, 1), persistent=False)
        self.provenance: dict = {}
        self.autocast: str | None = None

    @classmethod
    def check_settings(cls, variant: str, **settings) -> None:
        """Raise ``ValueError`` for a setting value this class cannot build ``variant`` with.

        Only the settings given are checked. Constructors call it first, and a grid calls it
        for each run's ``backbone_kwargs`` when it is planned
        (:func:`~gap_rl.models.backbones.check_backbone_kwargs`), before any demo is collected.
        """
        if variant not in cls.variants:
            raise ValueError(f"unknown {cls.family} variant {variant!r}; expected one of {sorted(cls.variants)}")
        size = settings.get("input_size", 1)
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise ValueError(f"{variant}: input_size must be a positive integer, got {size!r}")
        if "norm" in settings:
            check_norm(settings["norm"])

    @classmethod
    def official_checkpoint(cls, variant: str):
        """``variant``'s :class:`~gap_rl.models.backbones.weights.OfficialCheckpoint`."""
        return cls.variants[variant][1]

    @classmethod
    def weights_file(cls, variant: str, weights) -> Path:
        """The checkpoint file that ``weights`` (``"pretrained"`` or a path) names for ``variant``,
        downloaded first where it must be, without building the network: what a grid fetches
        before it starts, so missing weights stop it at once rather than after its demos."""
        return checkpoint_file(variant, weights, cls.official_checkpoint(variant))

    def freeze(self) -> None:
        self.frozen = True
        self.requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True):
        return super().train(False if self.frozen else mode)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        if images.shape[-2:] != (self.input_size, self.input_size):
            images = F.interpolate(
                images, size=(self.input_size, self.input_size), mode="bilinear",
                align_corners=False, antialias=True,
            )
        return (images - self.mean) / self.std

    def feature_map(self, images: torch.Tensor) -> torch.Tensor:
        """Preprocessed ``[B, 3, S, S]`` -> ``[B, C, h, w]``."""
        raise NotImplementedError

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.dim() < 4 or images.shape[-3] != 3:
            raise ValueError(f"{type(self).__name__} expects images [..., 3, H, W], got {tuple(images.shape)}")
        if not images.is_floating_point():
            raise TypeError(f"{type(self).__name__} expects float images in [0, 1], got {images.dtype}")
        lead = images.shape[:-3]
        flat = images.reshape(-1, *images.shape[-3:])
        images = self.preprocess(flat)
        with autocast_context(images.device, self.autocast):
            feats = self.feature_map(images)
        if self.autocast is not None:
            feats = feats.float()
        return feats.reshape(*lead, *feats.shape[1:])

    def output_shape(self, height: int, width: int) -> tuple[int, int, int]:
        """(C, h, w) for input images of the given size (probed once per size)."""
        shapes = self.__dict__.setdefault("_output_shapes", {})
        if (height, width) not in shapes:
            with torch.no_grad():
                probe = torch.zeros(1, 3, height, width, device=self.mean.device)
                shapes[height, width] = tuple(self(probe).shape[1:])
        return shapes[height, width]
