"""ResNet backbones read out at their last kept stage: R3M (frozen) and the end-to-end ResNet."""

from __future__ import annotations

import torch
from torch import nn
from torchvision.models import resnet

from gap_rl.models.backbones.base import Backbone, apply_norm
from gap_rl.models.backbones.weights import OfficialCheckpoint, load_into, resolve_weights

_STAGE_CHANNELS = {
    "resnet18": (64, 128, 256, 512),
    "resnet34": (64, 128, 256, 512),
    "resnet50": (256, 512, 1024, 2048),
}


def _r3m_state_dict(raw) -> dict:
    # R3M saves its DataParallel model under "r3m": the vision trunk is module.convnet.*,
    # the language heads (module.lang_enc / lang_rew) are not used here.
    state = raw["r3m"]
    prefix = "module.convnet."
    trunk = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    if not trunk:
        raise KeyError(prefix + "*")
    return trunk


def _torchvision_state_dict(raw) -> dict:
    # the classifier head is not part of a feature backbone
    return {k: v for k, v in raw.items() if not k.startswith("fc.")}


def _r3m(depth: int) -> OfficialCheckpoint:
    # TorchRL's mirror of the official R3M releases (the originals sit on Google Drive).
    name = f"r3m_{depth}"
    return OfficialCheckpoint(f"{name}.pt", f"https://pytorch.s3.amazonaws.com/models/rl/r3m/{name}.pt", _r3m_state_dict)


RESNET_VARIANTS = {
    "r3m_18": ("resnet18", _r3m(18)),
    "r3m_34": ("resnet34", _r3m(34)),
    "r3m_50": ("resnet50", _r3m(50)),
    "resnet18": ("resnet18", OfficialCheckpoint(
        "resnet18-f37072fd.pth", "https://download.pytorch.org/models/resnet18-f37072fd.pth",
        _torchvision_state_dict)),
    "resnet50": ("resnet50", OfficialCheckpoint(
        "resnet50-11ad3fa6.pth", "https://download.pytorch.org/models/resnet50-11ad3fa6.pth",
        _torchvision_state_dict)),
}


class ResNetBackbone(Backbone):
    """torchvision ResNet cut after ``stages`` residual stages (4 = the last conv stage).

    At 224 px and 4 stages the map is ``[2048, 7, 7]`` for ResNet-50. ``stages=3``
    halves the stride, a cheaper map for small images on CPU.
    """

    has_batchnorm = True
    family, variants = "ResNet", RESNET_VARIANTS

    @classmethod
    def check_settings(cls, variant: str, **settings) -> None:
        super().check_settings(variant, **settings)
        if settings.get("stages", 4) not in (1, 2, 3, 4):
            raise ValueError(f"{variant}: stages must be 1..4, got {settings['stages']!r}")

    def __init__(
        self,
        variant: str,
        weights=None,
        input_size: int = 224,
        frozen: bool = True,
        stages: int = 4,
        norm: str = "batch",
    ):
        self.check_settings(variant, input_size=input_size, stages=stages, norm=norm)
        arch, official = RESNET_VARIANTS[variant]
        super().__init__(input_size=input_size, frozen=frozen)
        self.variant = variant
        net = getattr(resnet, arch)(weights=None)
        net.fc = nn.Identity()
        state, self.provenance = resolve_weights(variant, weights, official)
        if state is not None:
            load_into(net, state, backbone=variant, source=self.provenance["source"])
        apply_norm(net, norm)
        kept = [net.layer1, net.layer2, net.layer3, net.layer4][:stages]
        self.trunk = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool, *kept)
        self.out_channels = _STAGE_CHANNELS[arch][stages - 1]
        self.stages = stages
        if frozen:
            self.freeze()

    def feature_map(self, images: torch.Tensor) -> torch.Tensor:
        return self.trunk(images)
