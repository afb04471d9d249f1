"""How large each masked entity appears in each camera, next to GAP's ``delta_min``.

GAP's div term keeps each keypoint at least ``delta_min`` (image-plane units, the image is
2 wide) from its nearest group-mate, while center and spread pull the group onto the
entity's mask. Where an entity's diameter is below ``delta_min`` the terms cannot all be
met: the group leaves the mask. This prints, per camera and entity of a demo or scene
file (collected with masks), how often it is visible, its median mask size in pixels, its
median equivalent radius ``sqrt(A / pi)``, the spread GAPLoss asks of its group and the
diameter over ``delta_min``. Example (docs/results/stack_cube/scenes_loss/)::

    python bench/mask_sizes.py results/_shared/demos/stack_cube_ee-demos-29d45d5595a4.hdf5 \\
        --num-demos 2000 --last 200 --out docs/results/stack_cube/scenes_loss/mask_sizes_scenes.json
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

from gap_rl.atomic import atomic_write_json  # noqa: E402
from gap_rl.keypoint_metrics import DELTA_MIN, SPREAD_SCALE, mask_sizes  # noqa: E402


def _plain(value) -> float | None:
    value = float(value)
    return None if math.isnan(value) else value  # an entity never in view


def file_mask_sizes(path: Path, num_demos: int | None, last: int | None, spread_scale: float) -> dict:
    """``{camera: {entity: {metric: value}}}`` over the file's last ``last`` of its first
    ``num_demos`` episodes (all when None), every frame of each."""
    from gap_rl.data import dataset_info, read_demos

    entities = dataset_info(path)["mask_entities"]
    if not entities:
        raise SystemExit(f"{path}: the episodes carry no masks (collect them with --masks)")
    episodes = read_demos(path, num_demos, with_masks=True)
    if last is not None:
        if last < 1 or last > len(episodes):
            raise SystemExit(f"--last {last}: the file's first {len(episodes)} episodes are what there is")
        episodes = episodes[-last:]
    out = {}
    for cam, names in entities.items():
        masks = torch.cat([ep.get((cam, "masks")) for ep in episodes])
        sizes = mask_sizes(masks, spread_scale)
        out[cam] = {name: {metric: _plain(values[i]) for metric, values in sizes.items()}
                    for i, name in enumerate(names)}
    return {"num_episodes": len(episodes), "num_frames": sum(len(ep) for ep in episodes), "cameras": out}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", type=Path, help="demo or scene file (robomimic HDF5 with masks)")
    p.add_argument("--num-demos", type=int, default=None, help="read the first N episodes (default all)")
    p.add_argument("--last", type=int, default=None, help="of those, measure only the last N (GAP's held-out end)")
    p.add_argument("--delta-min", type=float, default=DELTA_MIN)
    p.add_argument("--spread-scale", type=float, default=SPREAD_SCALE)
    p.add_argument("--out", type=Path, default=None, help="also write the figures here (JSON)")
    args = p.parse_args(argv)
    if not args.data.is_file():
        raise SystemExit(f"{args.data}: no such file")

    from gap_rl.loops.datasets import file_origin

    report = {"file": args.data.name, **file_origin(args.data), "delta_min": args.delta_min,
              "spread_scale": args.spread_scale,
              **file_mask_sizes(args.data, args.num_demos, args.last, args.spread_scale)}
    print(f"{report['file']} ({report['task']}, {report['episodes']}): {report['num_episodes']} episodes, "
          f"{report['num_frames']} frames; delta_min {args.delta_min}")
    print(f"{'camera':<10} {'entity':<10} {'visible':>7} {'pixels':>7} {'radius':>7} {'spread':>7} {'diam/dmin':>9}")
    for cam, rows in report["cameras"].items():
        for name, row in rows.items():
            if row["equivalent_radius"] is None:
                print(f"{cam:<10} {name:<10} {0:>7.2f}  never in view")
                continue
            row["diameter_over_delta_min"] = (2 * row["equivalent_radius"] / args.delta_min
                                              if args.delta_min > 0 else None)
            ratio = row["diameter_over_delta_min"]
            print(f"{cam:<10} {name:<10} {row['visible_fraction']:>7.2f} {row['pixels']:>7.0f} "
                  f"{row['equivalent_radius']:>7.3f} {row['spread_target']:>7.3f} "
                  f"{'-' if ratio is None else f'{ratio:.2f}':>9}")
    if args.out is not None:
        atomic_write_json(args.out, report)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
