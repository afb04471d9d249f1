"""How precisely can the keypoint adapter read where the objects are, from one camera?

A policy that must pick up and place an object needs its placement from the image. This
bench asks that question without a policy: it resets a task (ManiSkill or robosuite) at
``--train`` seeds and at ``--test`` other seeds, encodes one camera's first frame with the
frozen backbone, and trains the spatial adapter (from scratch, as the ``ss`` arm does) with
a small MLP head to regress each entity's world x/y. It prints the mean absolute error on
the held-out scenes, in cm, next to the error of always guessing the training mean.
``--yaw N`` also regresses each object's yaw, known up to a 1/N turn (1 for Square's nut,
whose handle fixes its orientation; 4 for a cube), and prints its error in degrees.

Views are compared with ``--view NAME:TASK:IMAGE_SIZE:INPUT_SIZE`` (repeatable); a task
with ``camera_fov`` (``stack_cube_ee_zoom``) shows what zooming the camera in buys, a
larger image size what resolution buys. ``--fresh afa:32`` probes the attentive pooler
(AFA, 32 wide) from scratch instead of the keypoint adapter; repeat ``--fresh`` to probe
several (``--fresh ss --fresh afa``). Example (docs/results/stack_cube/)::

    python bench/placement_probe.py --camera agentview --camera wrist \\
        --view stock84:stack_cube_ee:84:168 --view zoom84:stack_cube_ee_zoom:84:168 \\
        --out docs/results/stack_cube/placement_probe.json
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from gap_rl.numerics import pin_cpu_isa


@dataclass(frozen=True)
class View:
    name: str
    task: str
    image_size: int
    input_size: int

    @classmethod
    def parse(cls, text: str) -> "View":
        parts = text.split(":")
        if len(parts) != 4:
            raise argparse.ArgumentTypeError(f"--view {text!r}: expected NAME:TASK:IMAGE_SIZE:INPUT_SIZE")
        try:
            return cls(parts[0], parts[1], int(parts[2]), int(parts[3]))
        except ValueError:
            raise argparse.ArgumentTypeError(f"--view {text!r}: IMAGE_SIZE and INPUT_SIZE must be ints") from None


def yaw_of(quat_wxyz: np.ndarray) -> float:
    """Rotation about the world z axis of a unit quaternion (w, x, y, z), in radians."""
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def placement_targets(poses: dict, yaw_order: int = 0) -> np.ndarray:
    """What the probe regresses, ``[E, 2]`` or with ``yaw_order`` N > 0 ``[E, 4]``: each
    entity's world x/y, then the cosine and sine of N times its yaw (a yaw known up to a
    1/N turn reads the same at all N of its equivalent angles). ``poses``:
    ``Backend.object_poses()``."""
    rows = []
    for position, quat in poses.values():
        row = [position[0], position[1]]
        if yaw_order:
            angle = yaw_order * yaw_of(quat)
            row += [np.cos(angle), np.sin(angle)]
        rows.append(row)
    return np.asarray(rows, dtype=np.float32)


def scenes(task: str, image_size: int, seed_sets: list[list[int]], cameras: list[str], yaw_order: int = 0):
    """For each list of seeds, the first frames ``{camera: uint8 [N, H, W, 3]}`` and the
    targets ``[N, E, 2 or 4]`` there (:func:`placement_targets`; one env for all of them)."""
    from tqdm import tqdm

    from gap_rl.envs import make_env

    env = make_env(task, image_size=image_size)
    out = []
    try:
        for seeds in seed_sets:
            images = {c: [] for c in cameras}
            positions = []
            for seed in tqdm(seeds, desc=f"{task}@{image_size}px scenes", leave=False):
                env.set_seed(seed)
                td = env.reset()
                for c in cameras:
                    images[c].append(td[c, "pixels"].numpy())
                positions.append(placement_targets(env.backend.object_poses(), yaw_order))
            out.append(({c: np.stack(v) for c, v in images.items()}, np.stack(positions)))
    finally:
        env.close()
    return out


def frozen_encoder(input_size: int, weights: str | None, cameras: list[str]):
    """The runs' frozen Lite0 (stride 16) as a :class:`VFMEncoder` over ``cameras``."""
    from gap_rl.models.backbones import build_backbone
    from gap_rl.transforms.vfm_encoder import VFMEncoder

    net = build_backbone("efficientnet_lite0", weights=weights, input_size=input_size, out_stride=16)
    return VFMEncoder(net, cameras, chunk_size=64), dict(net.provenance)


class PlacementHead(nn.Module):
    """A pooler over the frozen features and an MLP from its output to the flat targets."""

    def __init__(self, pooler: nn.Module, num_targets: int):
        super().__init__()
        self.adapter = pooler
        self.head = nn.Sequential(nn.Linear(pooler.flat_dim, 256), nn.ReLU(), nn.Linear(256, num_targets))

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.head(self.adapter(feats).flatten(1))


def pooler_arg(text: str) -> str:
    """``--fresh``'s value, checked: ``ss``, ``afa`` or ``afa:OUT_DIM``."""
    from gap_rl.methods import POOLER_CHOICES

    name, _, width = text.partition(":")
    if name not in POOLER_CHOICES or (width and (name != "afa" or not width.isdigit() or int(width) < 1)):
        raise argparse.ArgumentTypeError(f"pooler {text!r}: expected 'ss', 'afa' or 'afa:OUT_DIM'")
    return text


def fresh_pooler(spec: str, channels: int, hidden: int) -> nn.Module:
    """A from-scratch pooler as a run builds it: ``ss`` (the keypoint adapter, 16 keypoints,
    ``hidden`` channels) or ``afa[:OUT_DIM]`` (the attentive pooler, 768 wide by default)."""
    from gap_rl.methods import POOLER_CHOICES, pooler_kwargs
    from gap_rl.models.adapters.io import build_adapter

    name, _, width = pooler_arg(spec).partition(":")
    kind = POOLER_CHOICES[name]
    cfg = {"num_keypoints": 16, "hidden_channels": hidden, "out_dim": int(width) if width else None}
    return build_adapter(kind, **pooler_kwargs(kind, channels, cfg))


def load_init(path: Path, camera: str, input_size: int) -> nn.Module:
    """``camera``'s adapter from a saved adapter folder (``gap-pretrain``'s ``<out>/adapter``)."""
    from gap_rl.models.adapters.io import load_adapters

    adapters, meta = load_adapters(path)
    if camera not in adapters:
        raise KeyError(f"{path}: no adapter for camera {camera!r} (it has {sorted(adapters)})")
    saved = (meta.get("backbone") or {}).get("kwargs", {}).get("input_size")
    if saved is not None and saved != input_size:
        raise ValueError(f"{path}: adapter trained on features of {saved} px backbone input, the view uses {input_size}")
    return adapters[camera]


def placement_errors(pred: torch.Tensor, y: torch.Tensor, yaw_order: int = 0) -> dict:
    """Mean absolute errors of predicted targets ``[N, E, 2 or 4]`` (:func:`placement_targets`):
    ``cm`` per entity and axis, and with a yaw ``yaw_deg`` per entity (the angle of the
    predicted cosine/sine against the true one, in degrees of yaw)."""
    out = {"cm": ((pred[..., :2] - y[..., :2]).abs().mean(0) * 100.0).tolist()}
    if yaw_order:
        gap = torch.atan2(pred[..., 3], pred[..., 2]) - torch.atan2(y[..., 3], y[..., 2])
        gap = torch.remainder(gap + torch.pi, 2 * torch.pi) - torch.pi
        out["yaw_deg"] = (torch.rad2deg(gap.abs()) / yaw_order).mean(0).tolist()
    return out


def fit_probe(train_x, train_y, test_x, test_y, *, steps: int, seed: int, batch: int = 64,
              init: nn.Module | None = None, hidden: int = 64, freeze_init: bool = False,
              pooler: str = "ss", yaw_order: int = 0) -> dict:
    """Held-out mean absolute error per entity and axis, in cm, and with ``yaw_order`` per
    entity in degrees of yaw (targets ``[N, E, 2 or 4]`` from :func:`placement_targets`,
    standardised). ``init``: the adapter to start from (a copy is trained, or with
    ``freeze_init`` kept fixed while only the head learns), else a fresh ``pooler``
    (:func:`fresh_pooler`)."""
    if freeze_init and init is None:
        raise ValueError("freeze_init needs an init adapter")
    if train_y.shape[-1] != (4 if yaw_order else 2):
        raise ValueError(f"targets of last size {train_y.shape[-1]} do not match yaw_order {yaw_order} "
                         f"(x/y, then cos/sin of the yaw when it is not 0)")
    torch.manual_seed(seed)
    flat_train = train_y.reshape(len(train_y), -1)
    mean, std = flat_train.mean(0), flat_train.std(0).clamp_min(1e-6)
    start = copy.deepcopy(init) if init is not None else fresh_pooler(pooler, train_x.shape[1], hidden)
    model = PlacementHead(start, flat_train.shape[1])
    if freeze_init:
        model.adapter.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(len(train_x), (batch,), generator=gen)
        loss = nn.functional.mse_loss(model(train_x[idx]), (flat_train[idx] - mean) / std)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"probe loss is {loss.item()} (seed {seed})")
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    model.eval()

    def errors(x, y):
        with torch.no_grad():
            pred = model(x) * std + mean
        return placement_errors(pred.reshape(y.shape), y, yaw_order)

    guess = placement_errors(mean.expand(len(test_y), -1).reshape(test_y.shape), test_y, yaw_order)
    out = {}
    for split, errs in (("test", errors(test_x, test_y)), ("train", errors(train_x, train_y)), ("mean_guess", guess)):
        out[f"{split}_cm"] = errs["cm"]
        if yaw_order:
            out[f"{split}_yaw_deg"] = errs["yaw_deg"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--view", type=View.parse, action="append", required=True,
                    help="NAME:TASK:IMAGE_SIZE:INPUT_SIZE (repeatable)")
    ap.add_argument("--camera", action="append", default=None, help="camera(s) to probe (default: agentview)")
    ap.add_argument("--train", type=int, default=200, help="training scenes (seeds 0..train-1)")
    ap.add_argument("--test", type=int, default=100, help="held-out scenes (seeds 100000..)")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--hidden", type=int, default=64, help="a fresh adapter's hidden channels (the grids': 64)")
    ap.add_argument("--probe-seeds", type=int, default=2, help="probe trainings per view and camera")
    ap.add_argument("--weights", default="pretrained", help="'pretrained', a checkpoint path, or 'random'")
    ap.add_argument("--init", action="append", default=[], metavar="NAME=ADAPTER_DIR",
                    help="also probe starting from this saved adapter (repeatable); the --fresh ones are always probed")
    ap.add_argument("--fresh", action="append", type=pooler_arg, default=None, metavar="POOLER",
                    help="from-scratch poolers to probe: 'ss' (the keypoint adapter, default), 'afa' or "
                         "'afa:OUT_DIM' (the attentive pooler; repeatable)")
    ap.add_argument("--frozen-too", action="store_true",
                    help="also probe each --init adapter kept frozen (only the head learns)")
    ap.add_argument("--yaw", type=int, default=0, metavar="N",
                    help="also regress each object's yaw, known up to a 1/N turn (1: no symmetry, as Square's "
                         "nut; 4: a cube); 0 (default): positions only")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    pin_cpu_isa()  # before PyTorch's first operation: gap_rl.numerics
    if args.yaw < 0:
        raise SystemExit(f"--yaw {args.yaw}: expected 0 (no yaw) or a symmetry order N >= 1")
    cameras = args.camera or ["agentview"]
    weights = None if args.weights == "random" else args.weights
    arms = []  # (name, fresh pooler or None, saved adapter folder or None, frozen)
    for spec in args.fresh or ["ss"]:
        arms.append(("scratch" if spec == "ss" else f"{spec}_scratch", spec, None, False))
    for item in args.init:
        name, sep, path = item.partition("=")
        if not sep or not name or not Path(path).is_dir():
            raise SystemExit(f"--init {item!r}: expected NAME=ADAPTER_DIR with an existing folder")
        arms.append((name, None, Path(path), False))
        if args.frozen_too:
            arms.append((f"{name}_frozen", None, Path(path), True))
    train_seeds = list(range(args.train))
    test_seeds = list(range(100000, 100000 + args.test))

    from gap_rl.atomic import atomic_write_json
    from gap_rl.envs import TASKS

    results, provenance = [], None
    for view in args.view:
        if view.task not in TASKS:
            raise SystemExit(f"--view {view.name}: unknown task {view.task!r}")
        start = time.time()
        (train_img, train_pos), (test_img, test_pos) = scenes(view.task, view.image_size, [train_seeds, test_seeds],
                                                              cameras, args.yaw)
        encoder, provenance = frozen_encoder(view.input_size, weights, cameras)
        for cam in cameras:
            train_x = encoder.encode(cam, torch.from_numpy(train_img[cam]))
            test_x = encoder.encode(cam, torch.from_numpy(test_img[cam]))
            for init_name, fresh, init_path, frozen in arms:
                init = None if init_path is None else load_init(init_path, cam, view.input_size)
                runs = [fit_probe(train_x, torch.from_numpy(train_pos), test_x, torch.from_numpy(test_pos),
                                  steps=args.steps, seed=s, init=init, hidden=args.hidden, freeze_init=frozen,
                                  pooler=fresh or "ss", yaw_order=args.yaw)
                        for s in range(args.probe_seeds)]
                test = np.mean([r["test_cm"] for r in runs], axis=0)
                row = {"view": view.name, "task": view.task, "camera_fov": dict(TASKS[view.task].camera_fov),
                       "image_size": view.image_size, "input_size": view.input_size, "camera": cam,
                       "init": init_name, "init_path": None if init_path is None else str(init_path), "init_frozen": frozen,
                       "pooler": fresh, "feature_shape": list(train_x.shape[1:]), "runs": runs,
                       "test_cm_mean": test.tolist(), "test_cm_overall": float(test.mean()),
                       "seconds": round(time.time() - start, 1)}
                yaw_note = ""
                if args.yaw:
                    row["test_yaw_deg_mean"] = np.mean([r["test_yaw_deg"] for r in runs], axis=0).tolist()
                    yaw_note = (f"; yaw {np.round(row['test_yaw_deg_mean'], 1).tolist()} deg (mean guess "
                                f"{np.round(runs[0]['mean_guess_yaw_deg'], 1).tolist()})")
                results.append(row)
                print(f"{view.name:>10} {cam:>9} {init_name:>8} features {tuple(train_x.shape[1:])}: held-out "
                      f"|error| {row['test_cm_overall']:.2f} cm (per entity x/y {np.round(test, 2).tolist()}; "
                      f"mean guess {np.mean(runs[0]['mean_guess_cm']):.2f} cm; train "
                      f"{np.mean([r['train_cm'] for r in runs]):.2f} cm){yaw_note}", flush=True)
    if args.out:
        record = {"bench": "placement_probe", "argv": list(sys.argv[1:] if argv is None else argv), "cameras": cameras, "train_seeds": [0, args.train - 1],
                  "test_seeds": [test_seeds[0], test_seeds[-1]], "steps": args.steps, "hidden": args.hidden,
                  "probe_seeds": args.probe_seeds, "yaw_order": args.yaw, "backbone": "efficientnet_lite0",
                  "backbone_provenance": provenance, "torch": torch.__version__, "results": results}
        atomic_write_json(args.out, record)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
