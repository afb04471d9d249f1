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


def backbone_config(args) -> dict:
    return {"name": args.backbone, "weights": args.weights, "init_seed": args.init_seed, **args.backbone_kwargs}
