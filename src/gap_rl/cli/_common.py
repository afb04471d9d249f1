"""Argument pieces shared by the pretrain / train / evaluate commands."""

from __future__ import annotations

import argparse
import json


def add_backbone_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("backbone")
    g.add_argument("--backbone", default="vc1", help="vc1 | dinov2 | r3m | resnet50 | resnet18 | ... (default vc1)")
    g.add_argument("--weights", default=None,
                   help="'pretrained' (official file), a checkpoint path, or omit for RANDOM init")
    g.add_argument("--backbone-kwargs", type=json.loads, default={},
                   help='JSON, e.g. \'{"input_size": 84, "stages": 3}\'')
    g.add_argument("--init-seed", type=int, default=0, help="seed of a random-init backbone")
    g.add_argument("--backbone-autocast", choices=["bf16"], default=None,
                   help="encode under bf16 autocast (changes the features: a separate feature-cache entry)")


def backbone_config(args) -> dict:
    from gap_rl.models.backbones.factory import backbone_settings

    return backbone_settings(args.backbone, args.weights, args.init_seed, args.backbone_kwargs,
                             args.backbone_autocast)


def device_arg(value: str) -> str:
    """argparse type of ``--device``: the name checked (not resolved: that happens where it runs)."""
    from gap_rl.devices import DeviceError, check_device_name

    try:
        return check_device_name(value)
    except DeviceError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_device_arg(p) -> None:
    p.add_argument("--device", type=device_arg, default="auto",
                   help="where the models run: 'auto' (CUDA when present, default), 'cpu', 'cuda' or 'cuda:N'")
