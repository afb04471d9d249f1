"""GAP pretraining of the per-camera keypoint adapters on a proxy dataset with masks.

    gap-pretrain --data data/lift.hdf5 --out runs/gap_lift \\
        --backbone vc1 --weights pretrained --steps 10000

Writes ``<out>/adapter`` (see :mod:`gap_rl.models.adapters.io`), a resumable
checkpoint in ``<out>/train`` (rerun the same command to continue), CSV logs and
``<out>/command.json`` (the arguments, package versions, git state and host,
:func:`gap_rl.cli._common.command_record`).

(``python -m gap_rl.pretrain`` is the same command.)
"""

from __future__ import annotations

import argparse
import json
import sys

from gap_rl.cli._common import (add_backbone_args, add_device_arg, backbone_config, command_record,
                                reports_user_errors)
from gap_rl.config import AdapterConfig, ProxyConfig
from gap_rl.numerics import pin_cpu_isa
from gap_rl.objectives import GAP_TERMS

# the run config's defaults are this command's defaults
PROXY, ADAPTER = ProxyConfig(), AdapterConfig()


@reports_user_errors("gap-pretrain")
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="gap-pretrain", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="proxy demos (robomimic HDF5 with masks)")
    p.add_argument("--out", required=True)
    p.add_argument("--num-demos", type=int, default=None, help="first N demos (default all)")
    p.add_argument("--entities", nargs="+", default=None, help="mask entities to supervise, in group order")
    p.add_argument("--terms", nargs="+", default=list(PROXY.terms), choices=GAP_TERMS)
    p.add_argument("--steps", type=int, default=PROXY.steps)
    p.add_argument("--batch-size", type=int, default=PROXY.batch_size)
    p.add_argument("--lr", type=float, default=PROXY.lr)
    p.add_argument("--num-keypoints", type=int, default=ADAPTER.num_keypoints)
    p.add_argument("--hidden", type=int, default=ADAPTER.hidden_channels, help="adapter hidden channels")
    p.add_argument("--seed", type=int, default=PROXY.seed)
    loss = p.add_argument_group("GAP loss (defaults: the paper's)")
    for term in GAP_TERMS:
        loss.add_argument(f"--lambda-{term}", type=float, default=getattr(PROXY, f"lambda_{term}"))
    loss.add_argument("--delta-min", type=float, default=PROXY.delta_min,
                      help="the div term's minimum keypoint spacing, in [-1, 1] image units")
    loss.add_argument("--spread-scale", type=float, default=PROXY.spread_scale,
                      help="spread target: this times sqrt(mask area / pi)")
    p.add_argument("--cache-dir", default=None, help="feature cache (default ~/.cache/gap_rl/features)")
    add_backbone_args(p)
    add_device_arg(p)
    args = p.parse_args(argv)
    pin_cpu_isa()  # a bad GAP_RL_CPU_ISA is the user's error; the pin itself came with gap_rl.cli

    from torchrl.record.loggers.csv import CSVLogger

    from gap_rl.atomic import atomic_write_json
    from gap_rl.data import dataset_info
    from gap_rl.devices import device_record, resolve_device
    from gap_rl.loops.datasets import (default_cache_dir, demos_with_features, mask_entities, select_entities,
                                       training_demos_record)
    from gap_rl.loops.pretrain import pretrain_gap
    from gap_rl.models.backbones.factory import backbone_from_config, backbone_meta

    dataset_info(args.data)  # a missing or malformed file stops here, before the backbone loads
    device = resolve_device(args.device)
    bb_cfg = backbone_config(args)
    backbone = backbone_from_config(bb_cfg, device=device)
    episodes = demos_with_features(args.data, backbone, args.cache_dir or default_cache_dir(), num_demos=args.num_demos)
    entities = select_entities(episodes, mask_entities(args.data), args.entities)
    proxy = ProxyConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, terms=list(args.terms),
                        entities=args.entities, seed=args.seed, delta_min=args.delta_min, spread_scale=args.spread_scale,
                        **{f"lambda_{t}": getattr(args, f"lambda_{t}") for t in GAP_TERMS})
    adapter = AdapterConfig(num_keypoints=args.num_keypoints, hidden_channels=args.hidden)
    logger = CSVLogger("pretrain", log_dir=args.out)
    summary = pretrain_gap(episodes, entities, args.out, proxy, adapter, backbone_meta=backbone_meta(bb_cfg, backbone),
                           logger=logger, device=device, data=training_demos_record(args.data, len(episodes)))
    atomic_write_json(f"{args.out}/command.json", command_record(p, args))
    report = {k: summary[k] for k in ("keypoints_before", "keypoints_after") if k in summary}
    print(json.dumps({"adapter": f"{args.out}/adapter", "backbone_pretrained": backbone.provenance["pretrained"],
                      **device_record(device, args.backbone_autocast), **report}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
