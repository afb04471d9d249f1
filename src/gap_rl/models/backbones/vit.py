"""ViT backbones whose patch tokens, CLS dropped, form the feature map: VC-1 and DINOv2."""

from __future__ import annotations

from functools import partial

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from gap_rl.models.backbones.base import Backbone
from gap_rl.models.backbones.weights import OfficialCheckpoint, load_into, resolve_weights


def _vc1_state_dict(raw) -> dict:
    # VC-1 ships the MAE training checkpoint: {"model": encoder + decoder weights, ...}.
    state = raw["model"]
    return {k: v for k, v in state.items() if not k.startswith(("decoder", "mask_token"))}


def _dinov2_state_dict(raw) -> dict:
    # DINOv2 hub checkpoints are flat; mask_token is only used by its iBOT training loss.
    return {k: v for k, v in raw.items() if k != "mask_token"}


# name -> (architecture, official checkpoint)
VIT_VARIANTS = {
    "vc1_vitb": (
        dict(patch_size=16, embed_dim=768, depth=12, num_heads=12, img_size=224, init_values=None),
        OfficialCheckpoint("vc1_vitb.pth", "https://dl.fbaipublicfiles.com/eai-vc/vc1_vitb.pth", _vc1_state_dict),
    ),
    "vc1_vitl": (
        dict(patch_size=16, embed_dim=1024, depth=24, num_heads=16, img_size=224, init_values=None),
        OfficialCheckpoint("vc1_vitl.pth", "https://dl.fbaipublicfiles.com/eai-vc/vc1_vitl.pth", _vc1_state_dict),
    ),
    "dinov2_vits14": (
        dict(patch_size=14, embed_dim=384, depth=12, num_heads=6, img_size=518, init_values=1e-5),
        OfficialCheckpoint(
            "dinov2_vits14_pretrain.pth",
            "https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/dinov2_vits14_pretrain.pth",
            _dinov2_state_dict,
        ),
    ),
    "dinov2_vitb14": (
        dict(patch_size=14, embed_dim=768, depth=12, num_heads=12, img_size=518, init_values=1e-5),
        OfficialCheckpoint(
            "dinov2_vitb14_pretrain.pth",
            "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitb14/dinov2_vitb14_pretrain.pth",
            _dinov2_state_dict,
        ),
    ),
}


class ViTBackbone(Backbone):
    """A plain ViT read out as ``[C, S/p, S/p]`` patch features after the final norm.

    The checkpoint's position embedding is kept at its training grid and resampled to
    the input size on the fly, so ``input_size`` may be any multiple of the patch size
    (224 by default; smaller on CPU).
    """

    family, variants = "ViT", VIT_VARIANTS

    @classmethod
    def check_settings(cls, variant: str, **settings) -> None:
        super().check_settings(variant, **settings)
        patch = cls.variants[variant][0]["patch_size"]
        if settings.get("input_size", 224) % patch != 0:
            raise ValueError(f"{variant}: input_size {settings['input_size']} is not a multiple of the patch size {patch}")

    def __init__(self, variant: str, weights=None, input_size: int = 224, frozen: bool = True):
        self.check_settings(variant, input_size=input_size)
        arch, official = VIT_VARIANTS[variant]
        super().__init__(input_size=input_size, frozen=frozen)
        self.variant = variant
        self.patch_size = arch["patch_size"]
        self.out_channels = arch["embed_dim"]
        self.vit = VisionTransformer(
            img_size=arch["img_size"],
            patch_size=arch["patch_size"],
            embed_dim=arch["embed_dim"],
            depth=arch["depth"],
            num_heads=arch["num_heads"],
            mlp_ratio=4.0,
            qkv_bias=True,
            init_values=arch["init_values"],
            norm_layer=partial(nn.LayerNorm, eps=1e-6),
            num_classes=0,
            global_pool="",
            dynamic_img_size=True,
        )
        state, self.provenance = resolve_weights(variant, weights, official)
        if state is not None:
            load_into(self.vit, state, backbone=variant, source=self.provenance["source"])
        if frozen:
            self.freeze()

    def feature_map(self, images: torch.Tensor) -> torch.Tensor:
        tokens = self.vit.forward_features(images)[:, self.vit.num_prefix_tokens :]
        h = images.shape[-2] // self.patch_size
        w = images.shape[-1] // self.patch_size
        return tokens.transpose(1, 2).reshape(images.shape[0], self.out_channels, h, w)
