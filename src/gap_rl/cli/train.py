"""Few-demo Diffusion Policy training with a frozen backbone (or end to end).

    gap-train --data data/can.hdf5 --num-demos 30 --method gap \\
        --adapter runs/gap_lift/adapter --out runs/can_gap --steps 3000

For ``gap`` / ``policy_pretrain`` the backbone is the one the adapter checkpoint
records. Writes ``<out>/policy`` (see :mod:`gap_rl.policy.io`), a resumable checkpoint
in ``<out>/train`` (rerun to continue), CSV logs and ``<out>/command.json`` (the arguments,
package versions, git state and host, :func:`gap_rl.cli._common.command_record`).

(``python -m gap_rl.train`` is the same command.)
"""

from __future__ import annotations

import argparse
import json
import sys

from gap_rl.cli._common import (add_backbone_args, add_device_arg, backbone_config, command_record,
                                reports_user_errors)
from gap_rl.config import AdapterConfig, PolicyConfig, TrainConfig
from gap_rl.methods import INIT_FROM_PRETRAINED, METHODS
from gap_rl.numerics import pin_cpu_isa

# the run config's defaults are this command's defaults
TRAIN, ADAPTER, POLICY = TrainConfig(), AdapterConfig(), PolicyConfig()


@reports_user_errors("gap-train")
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="gap-train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="target-task demos (robomimic HDF5)")
    p.add_argument("--out", required=True)
    p.add_argument("--num-demos", type=int, required=True)
    p.add_argument("--method", choices=METHODS, default="gap")
    p.add_argument("--adapter", help="adapter checkpoint folder (gap, policy_pretrain)")
    p.add_argument("--steps", type=int, default=TRAIN.steps)
    p.add_argument("--batch-size", type=int, default=TRAIN.batch_size)
    p.add_argument("--lr", type=float, default=TRAIN.lr)
    p.add_argument("--num-keypoints", type=int, default=ADAPTER.num_keypoints)
    p.add_argument("--hidden", type=int, default=ADAPTER.hidden_channels, help="adapter hidden channels")
    p.add_argument("--down-dims", type=int, nargs="+", default=POLICY.down_dims)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-dir", default=None)
    add_backbone_args(p)
    add_device_arg(p)
    args = p.parse_args(argv)
    pin_cpu_isa()  # a bad GAP_RL_CPU_ISA is the user's error; the pin itself came with gap_rl.cli

    import torch
    from torchrl.record.loggers.csv import CSVLogger

    from gap_rl.atomic import atomic_write_json
    from gap_rl.devices import device_record, resolve_device
    from gap_rl.loops.datasets import CAMERAS, default_cache_dir, policy_inputs
    from gap_rl.loops.train_policy import train_policy
    from gap_rl.methods import build_policy, trainable_parameters
    from gap_rl.models.adapters.io import load_adapters
    from gap_rl.models.backbones.factory import backbone_meta
    from gap_rl.data import dataset_info
    from gap_rl.policy.io import policy_meta, save_policy

    data_info = dataset_info(args.data)  # a missing or malformed file stops here, before any model loads
    device = resolve_device(args.device)
    pretrained, adapter_cfg = None, {"num_keypoints": args.num_keypoints, "hidden_channels": args.hidden}
    bb_cfg = backbone_config(args)
    if args.method in INIT_FROM_PRETRAINED:
        if not args.adapter:
            p.error(f"--method {args.method} needs --adapter")
        pretrained, meta = load_adapters(args.adapter)
        recorded = meta["backbone"]
        bb_cfg = {"name": recorded["name"], "weights": args.weights if args.weights else None,
                  "init_seed": recorded.get("init_seed", 0), **recorded.get("kwargs", {})}
        if recorded["provenance"].get("pretrained") and not args.weights:
            p.error("the adapter was trained on a pretrained backbone: pass the same --weights")
        adapter_cfg = {"num_keypoints": meta["kwargs"].get("num_keypoints", args.num_keypoints),
                       "hidden_channels": meta["kwargs"].get("hidden_channels", args.hidden)}
    episodes, channels, frozen, backbones, bb_cfg = policy_inputs(
        args.method, bb_cfg, args.data, args.cache_dir or default_cache_dir(), num_demos=args.num_demos,
        device=device)
    reference = frozen if frozen is not None else backbones[CAMERAS[0]]
    policy_cfg = {"down_dims": args.down_dims}
    torch.manual_seed(args.seed)
    policy = build_policy(args.method, cameras=CAMERAS, channels=channels, proprio_dim=episodes[0]["observation"].shape[-1],
                          action_dim=episodes[0]["action"].shape[-1], adapter_cfg=adapter_cfg, policy_cfg=policy_cfg,
                          e2e_backbones=backbones, pretrained_adapters=pretrained)
    cfg = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr)
    summary = train_policy(episodes, policy, args.out, cfg, seed=args.seed, logger=CSVLogger("train", log_dir=args.out),
                           device=device)
    trained = summary["ema_policy"]
    save_policy(f"{args.out}/policy", trained, policy_meta(
        args.method, CAMERAS, channels, episodes, adapter_cfg, policy_cfg, backbone_meta(bb_cfg, reference),
        num_demos=args.num_demos, seed=args.seed, data=str(args.data), image_size=data_info["image_size"]))
    atomic_write_json(f"{args.out}/command.json", command_record(p, args))
    print(json.dumps({"policy": f"{args.out}/policy", "params": trainable_parameters(policy),
                      "backbone_pretrained": reference.provenance["pretrained"],
                      "last": summary["fit"]["last"], **device_record(device, bb_cfg.get("autocast"))}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
