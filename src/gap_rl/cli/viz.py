"""``gap-viz`` (or ``python -m gap_rl.viz``): keypoint overlays and keypoint metrics from the command line.

Subcommands::

    demo    --data F.hdf5 (--adapter DIR | --random-adapter) [--demo 0] --out out.mp4|.gif
    frame   --data F.hdf5 (--adapter DIR | --random-adapter) [--demo 0] --step 10 --out x.png
    video   --input in.mp4 --adapter DIR [--camera agentview] --out out.mp4
    env     --task lift (--adapter DIR | --random-adapter) [--steps 40] --out out.mp4
    metrics --data F.hdf5 (--adapter DIR | --random-adapter) [--num-demos 5] --out report.json

``--report r.json`` on ``demo`` / ``env`` also writes the keypoint metrics of the clip.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gap_rl.cli._common import add_device_arg, reports_user_errors

RANDOM_BANNER = "!" * 78


def _weights_arg(value: str):
    if value == "meta":
        return "meta"
    if value.lower() in ("none", "random"):
        return None
    return value  # "pretrained" or a path


def _add_adapter_args(p: argparse.ArgumentParser, allow_random: bool = True) -> None:
    g = p.add_argument_group("keypoints")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--adapter", type=Path, help="adapter checkpoint folder (adapter.json + adapter.safetensors)")
    if allow_random:
        src.add_argument("--random-adapter", action="store_true",
                         help="use a RANDOMLY initialised adapter (pipeline check only; keypoints are meaningless)")
    g.add_argument("--weights", type=_weights_arg, default="meta",
                   help="backbone weights: 'meta' (as the checkpoint records, default), 'pretrained', 'none', or a file")
    g.add_argument("--backbone", default="resnet18", help="random adapter only: backbone name (default resnet18)")
    g.add_argument("--backbone-kwargs", type=json.loads, default={"stages": 3},
                   help='random adapter only: JSON kwargs for the backbone (default {"stages": 3})')
    g.add_argument("--keypoints-per-entity", type=int, default=4, help="random adapter only (default 4)")
    add_device_arg(g)
    g.add_argument("--chunk-size", type=int, default=32, help="frames per backbone batch (default 32)")


def _add_render_args(p: argparse.ArgumentParser, *, default_scale: int | None = 4) -> None:
    g = p.add_argument_group("drawing")
    g.add_argument("--out", type=Path, required=True, help="output file: .png, .mp4 or .gif")
    g.add_argument("--scale", type=int, default=default_scale,
                   help=f"integer upscaling before drawing (default {default_scale or 'auto: at least 320 px'})")
    g.add_argument("--masks", dest="mask_style", default="outline", choices=("outline", "tint", "both", "none"),
                   help="how to draw entity masks (default outline)")
    g.add_argument("--fps", type=float, default=None, help="playback rate (default: the source's)")
    g.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_window_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", type=int, default=0, help="first step (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="at most this many frames")
    p.add_argument("--stride", type=int, default=1, help="keep every n-th frame (default 1)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gap-viz", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="overlay video of a stored demo")
    p.add_argument("--data", type=Path, required=True, help="robomimic-layout HDF5 demo file")
    p.add_argument("--demo", type=int, default=0, help="demo position in numeric order (default 0)")
    p.add_argument("--cameras", nargs="+", default=None, help="cameras to show (default: all in the file)")
    _add_window_args(p)
    p.add_argument("--report", type=Path, default=None, help="also write keypoint metrics of this demo (JSON)")
    _add_adapter_args(p)
    _add_render_args(p)

    p = sub.add_parser("frame", help="overlay PNG of one step of a stored demo")
    p.add_argument("--data", type=Path, required=True, help="robomimic-layout HDF5 demo file")
    p.add_argument("--demo", type=int, default=0, help="demo position in numeric order (default 0)")
    p.add_argument("--step", type=int, default=0, help="time step within the demo (default 0)")
    p.add_argument("--cameras", nargs="+", default=None, help="cameras to show (default: all in the file)")
    _add_adapter_args(p)
    _add_render_args(p)

    p = sub.add_parser("video", help="zero-shot keypoints on any video file through one camera's adapter")
    p.add_argument("--input", type=Path, required=True, help="video file imageio can read (mp4, gif, ...)")
    p.add_argument("--camera", default="agentview", help="whose adapter to use (default agentview)")
    p.add_argument("--entities", nargs="+", default=None,
                   help="group names for the legend (default: the adapter's for that camera)")
    p.add_argument("--size", type=int, default=224, help="resize frames to this many px (default 224)")
    p.add_argument("--crop", choices=("center", "none"), default="center", help="square crop first (default center)")
    _add_window_args(p)
    _add_adapter_args(p, allow_random=True)
    _add_render_args(p, default_scale=None)

    p = sub.add_parser("env", help="overlay video of an env rollout (random or zero actions)")
    p.add_argument("--task", required=True, help="task name from gap_rl.envs.TASKS")
    p.add_argument("--steps", type=int, default=40, help="rollout length (default 40)")
    p.add_argument("--actions", choices=("random", "zero"), default="random", help="(default random)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--image-size", type=int, default=84, help="camera resolution (default 84)")
    p.add_argument("--cameras", nargs="+", default=None, help="cameras to show (default: all)")
    p.add_argument("--report", type=Path, default=None, help="also write keypoint metrics of the rollout (JSON)")
    _add_adapter_args(p)
    _add_render_args(p)

    p = sub.add_parser("metrics", help="keypoint metrics (JSON) over demos with masks")
    p.add_argument("--data", type=Path, required=True, help="robomimic-layout HDF5 demo file with masks")
    p.add_argument("--demos", type=int, nargs="+", default=None,
                   help="demo positions to score (default: the first --num-demos)")
    p.add_argument("--num-demos", type=int, default=5, help="how many demos when --demos is not given (default 5)")
    p.add_argument("--cameras", nargs="+", default=None)
    p.add_argument("--out", type=Path, required=True, help="report file (.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_adapter_args(p)
    return parser


def _announce_random(kind: str) -> None:
    print(f"{RANDOM_BANNER}\n!! NOTE: {kind} is RANDOMLY INITIALISED. The keypoints drawn are NOT GAP-pretrained\n"
          f"!! and mean nothing; this only checks the pipeline end to end.\n{RANDOM_BANNER}", file=sys.stderr)


def _predictor(args, clip):
    from gap_rl.devices import resolve_device
    from gap_rl.viz.predictor import KeypointPredictor
    from gap_rl.viz.render import clip_entities

    cameras = clip.cameras

    device = resolve_device(args.device)
    if getattr(args, "random_adapter", False):
        _announce_random("the keypoint adapter")
        entities = clip_entities(clip, None)
        missing = [c for c in cameras if c not in entities]
        if missing:
            raise KeyError(f"--random-adapter needs entity names for camera(s) {missing} (from the masks/task)")
        weights = None if args.weights == "meta" else args.weights
        return KeypointPredictor.random(
            cameras, entities, keypoints_per_entity=args.keypoints_per_entity, backbone=args.backbone,
            backbone_kwargs=args.backbone_kwargs, weights=weights, device=device, chunk_size=args.chunk_size,
        )
    predictor = KeypointPredictor.from_checkpoint(args.adapter, weights=args.weights, device=device,
                                                  chunk_size=args.chunk_size)
    if not predictor.backbone.provenance.get("pretrained", False):
        _announce_random(f"the backbone ({predictor.meta['backbone']['name']})")
        if "init_seed" not in predictor.meta["backbone"]:
            print("!! The checkpoint records no init seed for its random backbone, so the one drawn here\n"
                  "!! differs from training and these keypoints do not match the ones seen there.", file=sys.stderr)
    return predictor


def _title(predictor) -> str:
    return "RANDOM ADAPTER" if predictor.is_random else ""


def _window(clip, args):
    stop = None if args.max_steps is None else args.start + args.max_steps * args.stride
    return clip.select(start=args.start, stop=stop, stride=args.stride)


def _write_json(path: Path, payload: dict) -> None:
    from gap_rl.atomic import atomic_write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, payload)


def _overlay(args, clip, extra_meta: dict) -> int:
    from gap_rl.viz.render import clip_entities, clip_report, predict_clip, render_clip

    predictor = _predictor(args, clip)
    entities = clip_entities(clip, predictor)
    keypoints = predict_clip(clip, predictor, progress=not args.quiet)
    scale = args.scale
    if scale is None:  # auto: at least 320 px on the short side
        short = min(min(p.shape[1:3]) for p in clip.pixels.values())
        scale = max(1, -(-320 // short))
    render_clip(clip, keypoints, args.out, entities=entities, scale=scale, mask_style=args.mask_style,
                fps=args.fps, title=_title(predictor), progress=not args.quiet)
    print(f"wrote {args.out} ({1 if args.out.suffix.lower() == '.png' else len(clip)} frame(s), "
          f"cameras {clip.cameras})", file=sys.stderr)
    report_path = getattr(args, "report", None)
    if report_path is not None:
        report = clip_report(clip, keypoints, entities)
        report["source"] = {**extra_meta, "adapter": str(args.adapter) if args.adapter else "RANDOM",
                            "frames": len(clip), "backbone_provenance": predictor.backbone.provenance}
        _write_json(report_path, report)
        print(f"wrote {report_path}", file=sys.stderr)
    return 0


def cmd_demo(args) -> int:
    from gap_rl.viz.sources import clip_from_demo

    clip = _window(clip_from_demo(args.data, args.demo, cameras=args.cameras), args)
    return _overlay(args, clip, {"data": str(args.data), "demo": args.demo})


def cmd_frame(args) -> int:
    from gap_rl.viz.sources import clip_from_demo

    if args.out.suffix.lower() != ".png":
        raise ValueError(f"frame writes a .png, got --out {args.out}")
    clip = clip_from_demo(args.data, args.demo, cameras=args.cameras)
    if not 0 <= args.step < len(clip):
        raise IndexError(f"{args.data} demo {args.demo}: --step {args.step} out of range (0..{len(clip) - 1})")
    return _overlay(args, clip.select(start=args.step, stop=args.step + 1), {})


def cmd_video(args) -> int:
    from gap_rl.viz.sources import clip_from_video

    clip = clip_from_video(args.input, args.camera, start=args.start, max_frames=args.max_steps,
                           stride=args.stride, size=args.size, crop=args.crop)
    if args.entities:
        clip.entities[args.camera] = list(args.entities)
    elif args.random_adapter:
        clip.entities[args.camera] = ["group0"]
    return _overlay(args, clip, {})


def cmd_env(args) -> int:
    from gap_rl.viz.sources import clip_from_env

    clip = clip_from_env(args.task, args.steps, image_size=args.image_size, actions=args.actions,
                         seed=args.seed, cameras=args.cameras)
    return _overlay(args, clip, {"task": args.task, "actions": args.actions, "seed": args.seed})


def cmd_metrics(args) -> int:
    import torch

    from gap_rl.data import list_demos
    from gap_rl.keypoint_metrics import keypoint_report
    from gap_rl.viz.render import clip_entities, predict_clip
    from gap_rl.viz.sources import clip_from_demo

    available = len(list_demos(args.data))
    demos = args.demos if args.demos is not None else list(range(min(args.num_demos, available)))
    predictor, keypoints, masks, episode_ids, entities = None, {}, {}, [], None
    for i, demo in enumerate(demos):
        clip = clip_from_demo(args.data, demo, cameras=args.cameras)
        if not clip.masks:
            raise KeyError(f"{args.data} demo {demo}: no masks stored (obs/<camera>_masks), nothing to score")
        clip = clip.select(cameras=[c for c in clip.cameras if c in clip.masks])
        if predictor is None:
            predictor = _predictor(args, clip)
        entities = clip_entities(clip, predictor)
        for cam, kp in predict_clip(clip, predictor, progress=not args.quiet).items():
            keypoints.setdefault(cam, []).append(kp)
            masks.setdefault(cam, []).append(clip.masks[cam])
        episode_ids += [i] * len(clip)
    if predictor is None:
        raise ValueError(f"{args.data}: no demos selected")
    report = keypoint_report({c: torch.cat(v) for c, v in keypoints.items()},
                             {c: torch.cat(v) for c, v in masks.items()}, entities, torch.tensor(episode_ids))
    report["source"] = {"data": str(args.data), "demos": demos,
                        "adapter": str(args.adapter) if args.adapter else "RANDOM",
                        "backbone_provenance": predictor.backbone.provenance}
    _write_json(args.out, report)
    print(json.dumps({cam: r["mean"] for cam, r in report["cameras"].items()}, indent=1))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


COMMANDS = {"demo": cmd_demo, "frame": cmd_frame, "video": cmd_video, "env": cmd_env, "metrics": cmd_metrics}


# a frame or demo index out of range, a camera or entity the file does not hold
@reports_user_errors("gap-viz", also=(KeyError, ValueError, IndexError, TypeError))
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return COMMANDS[args.command](args)
