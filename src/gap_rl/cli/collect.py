"""``gap-collect``: scripted-expert demonstrations into a robomimic-layout HDF5 file.

    gap-collect --task can --num-demos 50 --out data/can.hdf5 \\
        --image-size 84 --masks --seed 0 [--max-tries N]

(``python -m gap_rl.collect`` is the same command.) Resumable: rerun the same command
after an interruption and it continues where the file stopped. Exit status 0 when the
file holds ``--num-demos`` demos, 1 when the try budget ran out first, 130 on Ctrl-C.
The loop itself is :func:`gap_rl.data.collection.collect`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gap_rl.cli._common import reports_user_errors
from gap_rl.data._common import FRAME_SOURCES
from gap_rl.numerics import pin_cpu_isa

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gap-collect",
        description="Collect successful scripted-expert demos into a robomimic-layout HDF5 file "
        "(resumable: rerun the same command to continue). The experts are scripted and the "
        "simulators run on the CPU, so no model runs here and there is no --device.",
    )
    p.add_argument("--task", required=True, help="task name (gap_rl.envs.TASKS)")
    p.add_argument("--num-demos", type=int, required=True, help="successful demos the file should hold")
    p.add_argument("--out", type=Path, required=True, help="output .hdf5 file (appended to if present)")
    p.add_argument("--image-size", type=int, default=84)
    p.add_argument("--masks", action="store_true", help="also record per-entity segmentation masks")
    p.add_argument("--seed", type=int, default=0, help="base seed; try i uses seed + i")
    p.add_argument("--max-tries", type=int, default=None,
                   help="episodes this run may try (default 10 x missing demos)")
    p.add_argument("--max-episode-steps", type=int, default=None)
    p.add_argument("--frames", choices=FRAME_SOURCES, default="demos",
                   help="demos: the scripted expert's successful episodes; resets: one reset frame per seed, "
                   "no expert (for GAP pre-training only: the actions just hold still)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@reports_user_errors("gap-collect")
def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    pin_cpu_isa()  # a bad GAP_RL_CPU_ISA is the user's error; the pin itself came with gap_rl.cli
    from gap_rl.data.collection import collect

    try:
        report = collect(
            args.task, args.num_demos, args.out, seed=args.seed, image_size=args.image_size,
            masks=args.masks, max_tries=args.max_tries, max_episode_steps=args.max_episode_steps,
            progress=not args.no_progress, frames=args.frames,
        )
    except KeyboardInterrupt:
        print(f"\ninterrupted; demos written so far are safe in {args.out}. "
              f"Rerun the same command to continue.", file=sys.stderr)
        return 130
    print(report.summary())
    return 0 if report.complete else 1


if __name__ == "__main__":
    sys.exit(main())
