"""Throughput of the pipeline's stages on this machine (prints measured figures).

  python bench/perf.py                       # everything, CPU-sized settings
  python bench/perf.py --only backbones gap  # a subset
  python bench/perf.py --json perf.json

Stages: backbone frames/s encoded; GAP pretraining steps/s and policy training
steps/s, each with the feature cache (adapter on stored features) and without it
(backbone run on every batch); end-to-end (E-E) policy training, the backbone
trained with the policy (``e2e``, default: the default grid's Lite0 at 168 px); in evaluation, the policy's ms per env step (backbone
in the env on every frame, or in the actor when it replans; and with only the frames the
actor reads rendered, as ``gap_rl.evaluate`` runs by default) against a bare env step.
Training stages use synthetic frames (no simulator); evaluation uses a real task.
Backbones are randomly initialised here (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

warnings.filterwarnings("ignore", message=".*RANDOMLY INITIALISED.*")

from gap_rl.data import make_frame_buffer, make_sequence_buffer  # noqa: E402
from gap_rl.data.synthetic import synthetic_episodes  # noqa: E402
from gap_rl.loops.datasets import features_as_float  # noqa: E402
from gap_rl.methods import build_policy  # noqa: E402
from gap_rl.models.adapters import KeypointAdapter  # noqa: E402
from gap_rl.models.backbones.factory import backbone_from_config, trainable_settings  # noqa: E402
from gap_rl.objectives import GAP_TERMS, PAPER_TERMS, GAPLoss  # noqa: E402
from gap_rl.objectives.diffusion import DiffusionPolicyLoss  # noqa: E402

CAMS = ("agentview", "wrist")
CPU_BACKBONE = {"name": "resnet18", "stages": 3, "input_size": 84}


def timed(fn, n: int, warmup: int = 2) -> float:
    """Calls per second of ``fn`` over ``n`` calls after ``warmup``."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def bench_backbones(args) -> dict:
    out = {}
    specs = [CPU_BACKBONE, {"name": "r3m_18", "input_size": 224}, {"name": "r3m", "input_size": 224},
             {"name": "dinov2", "input_size": 224}, {"name": "vc1", "input_size": 224}]
    images = torch.rand(args.batch, 3, args.image_size, args.image_size)
    for spec in specs:
        net = backbone_from_config(spec)
        with torch.no_grad():
            rate = timed(lambda: net(images), n=args.backbone_batches, warmup=1) * args.batch
        label = f"{spec['name']}@{spec['input_size']}"
        out[label] = rate
        print(f"backbone {label:>18}: {rate:8.1f} frames/s  (map {net.output_shape(args.image_size, args.image_size)})")
    return out


def _episodes(args):
    return synthetic_episodes(args.episodes, args.length, size=args.image_size, seed=0)


def _with_features(episodes, backbone):
    out = []
    for ep in episodes:
        ep = ep.clone()
        for cam in CAMS:
            px = ep.get((cam, "pixels")).permute(0, 3, 1, 2).float() / 255
            with torch.no_grad():
                ep.set((cam, "features"), backbone(px).half())
        out.append(ep)
    return out


def _pixels_to_features(backbone):
    def prepare(batch):
        for cam in CAMS:
            px = batch.get((cam, "pixels"))
            images = px.movedim(-1, -3).float() / 255
            with torch.no_grad():
                batch.set((cam, "features"), backbone(images))
        return batch

    return prepare


def _optimisation_step(buffer, loss, optim, prepare):
    """One sample -> loss -> backward -> step, as the training loop does it."""

    def step():
        losses = loss(prepare(buffer.sample()))
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        optim.zero_grad()
        total.backward()
        optim.step()

    return step


def _training_data(args):
    """The CPU backbone, synthetic episodes, and the same episodes with features added."""
    backbone = backbone_from_config(CPU_BACKBONE)
    episodes = _episodes(args)
    return backbone, episodes, _with_features(episodes, backbone)


def bench_gap(args) -> dict:
    backbone, episodes, cached = _training_data(args)
    cached_keys = [(c, k) for c in CAMS for k in ("features", "masks")]
    pixels = torch.cat([e[(CAMS[0], "masks")].flatten(-2).sum(-1).float() for e in cached])
    print(f"GAP masks: {pixels.mean():.0f} px on average (the cover term costs a distance per keypoint and mask pixel)")
    out = {}
    for hidden in args.hidden:
        adapters = {cam: KeypointAdapter(backbone.out_channels, 16, hidden) for cam in CAMS}
        net = TensorDictSequential(*[TensorDictModule(adapters[c], [(c, "features")], [(c, "keypoints")]) for c in CAMS])
        for label, terms, eps, keys, prep in (
            ("cache", PAPER_TERMS, cached, cached_keys, features_as_float),
            ("no-cache", PAPER_TERMS, episodes, [(c, k) for c in CAMS for k in ("pixels", "masks")],
             _pixels_to_features(backbone)),
            ("cache+cover", GAP_TERMS, cached, cached_keys, features_as_float),  # the opt-in cover term
        ):
            loss = GAPLoss(net, cameras=CAMS, terms=terms)
            optim = torch.optim.AdamW(loss.parameters(), lr=1e-3)
            rb = make_frame_buffer(eps, keys=keys, batch_size=64, seed=0)
            rate = timed(_optimisation_step(rb, loss, optim, prep), n=args.train_steps)
            out[f"hidden{hidden}/{label}"] = rate
            print(f"GAP pretraining (hidden {hidden:3d}, batch 64, 2 cams, {label:>11}): {rate:6.1f} steps/s"
                  f"  -> 10k steps in {10_000 / rate / 60:5.1f} min")
    return out


def _policy(args, channels: int, action_dim: int, method: str = "ss", e2e_backbones=None):
    """The timed policy: a spatial-softmax adapter (--policy-hidden) and U-Net (--down-dims)."""
    return build_policy(method, cameras=CAMS, channels=channels, proprio_dim=9, action_dim=action_dim,
                        adapter_cfg={"num_keypoints": 16, "hidden_channels": args.policy_hidden},
                        policy_cfg={"down_dims": tuple(args.down_dims)}, e2e_backbones=e2e_backbones)


def _fit_normalizers(policy, episodes):
    """The policy's action and proprio normalisers fitted on ``episodes``, as training does."""
    policy.action_normalizer.fit(torch.cat([e["action"] for e in episodes]))
    policy.proprio_normalizer.fit(torch.cat([e["observation"] for e in episodes]))
    return policy


def bench_policy(args) -> dict:
    backbone, episodes, cached = _training_data(args)
    out = {}
    policy = _fit_normalizers(_policy(args, backbone.out_channels, action_dim=7), episodes)
    loss = DiffusionPolicyLoss(policy)
    optim = torch.optim.AdamW(loss.parameters(), lr=3e-4)
    for label, eps, key, prep in (("cache", cached, "features", features_as_float),
                                  ("no-cache", episodes, "pixels", _pixels_to_features(backbone))):
        rb = make_sequence_buffer(eps, keys=[(c, key) for c in CAMS] + ["observation"], batch_size=args.policy_batch,
                                  seed=0)
        rate = timed(_optimisation_step(rb, loss, optim, prep), n=args.train_steps)
        out[label] = rate
        print(f"policy training (U-Net {'/'.join(map(str, args.down_dims))}, adapter {args.policy_hidden}, "
              f"batch {args.policy_batch}, {label:>8}): {rate:6.2f} steps/s")
    return out


def bench_e2e(args) -> dict:
    """Policy training with the backbone trained end to end (method ``e2e``): every step
    runs the backbone forward and backward on ``batch x history x 2 cameras`` frames."""
    spec = trainable_settings({"weights": None, **json.loads(args.e2e_backbone)})
    backbones = {cam: backbone_from_config(spec) for cam in CAMS}
    episodes = _episodes(args)
    policy = _fit_normalizers(_policy(args, backbones[CAMS[0]].out_channels, action_dim=7, method="e2e",
                                      e2e_backbones=backbones), episodes)
    loss = DiffusionPolicyLoss(policy).train()
    optim = torch.optim.AdamW([p for p in loss.parameters() if p.requires_grad], lr=3e-4)
    rb = make_sequence_buffer(episodes, keys=[(c, "pixels") for c in CAMS] + ["observation"],
                              batch_size=args.policy_batch, seed=0)
    rate = timed(_optimisation_step(rb, loss, optim, lambda batch: batch), n=args.e2e_steps, warmup=1)
    trainable = sum(p.numel() for p in backbones[CAMS[0]].parameters() if p.requires_grad) * len(CAMS)
    label = f"{spec['name']}@{spec.get('input_size')}"
    print(f"E-E policy training ({label}, norm {spec.get('norm', 'as built')}, {trainable / 1e6:.1f}M backbone "
          f"parameters trained, {args.image_size} px frames, batch {args.policy_batch}, U-Net "
          f"{'/'.join(map(str, args.down_dims))}): {1 / rate:6.1f} s/step -> 2,000 steps in {2000 / rate / 3600:5.1f} h")
    return {"backbone": spec, "steps_per_second": rate, "seconds_per_step": 1 / rate,
            "backbone_parameters_trained": trainable}


def matmul_peak(n: int = 2048, repeats: int = 10, dtype=torch.float32) -> float:
    """This machine's achieved FLOP/s on a large square matmul (the practical peak)."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    return 2 * n**3 / (1 / timed(lambda: a @ b, n=repeats, warmup=2))


def _policy_step_flops(loss, batch) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        losses = loss(batch)
        sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
    loss.zero_grad(set_to_none=True)
    return float(counter.get_total_flops())


def bench_policy_flops(args) -> dict:
    """The default grid's policy step (cached features, batch ``--policy-batch``) split
    into input pipeline (sample + cast), forward, backward and optimiser, and its achieved
    FLOP/s (``torch.utils.flop_counter``) against this machine's fp32 matmul peak."""
    import statistics

    c, h, w = args.feature_shape
    g = torch.Generator().manual_seed(0)
    episodes = [TensorDict({**{(cam, "features"): torch.randn(args.length, c, h, w, generator=g).half() for cam in CAMS},
                            "observation": torch.randn(args.length, 9, generator=g),
                            "action": torch.rand(args.length, 7, generator=g) * 2 - 1}, batch_size=[args.length])
                for _ in range(args.episodes)]
    policy = _fit_normalizers(_policy(args, c, action_dim=7), episodes)
    loss = DiffusionPolicyLoss(policy)
    params = [p for p in loss.parameters() if p.requires_grad]
    optim = torch.optim.AdamW(params, lr=3e-4, weight_decay=1e-6, fused=True)
    rb = make_sequence_buffer(episodes, keys=[(cam, "features") for cam in CAMS] + ["observation"],
                              batch_size=args.policy_batch, seed=0)
    flops = _policy_step_flops(loss, features_as_float(rb.sample()))
    parts: dict[str, list[float]] = {"input": [], "forward": [], "backward": [], "optimiser": []}
    for i in range(args.train_steps + 3):
        t0 = time.perf_counter()
        batch = features_as_float(rb.sample())
        t1 = time.perf_counter()
        losses = loss(batch)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        t2 = time.perf_counter()
        optim.zero_grad(set_to_none=True)
        total.backward()
        t3 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optim.step()
        t4 = time.perf_counter()
        if i >= 3:  # warm-up
            for k, v in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                parts[k].append(v)
    med = {k: statistics.median(v) for k, v in parts.items()}
    step = sum(med.values())
    peak = matmul_peak()
    out = {"flops_per_step": flops, "matmul_peak_flops": peak, "seconds": med, "step_s": step,
           "steps_per_second": 1 / step, "flops_per_s_fwd_bwd": flops / (med["forward"] + med["backward"]),
           "flops_per_s_step": flops / step, "input_share": med["input"] / step,
           "outside_fwd_bwd_share": (med["input"] + med["optimiser"]) / step}
    print(f"policy step (features {c}x{h}x{w}, adapter h{args.policy_hidden}, U-Net {'/'.join(map(str, args.down_dims))}, batch {args.policy_batch}, "
          f"{torch.get_num_threads()} thread(s)): {flops / 1e9:.2f} GFLOP/step, {1 / step:.2f} steps/s")
    print("  median s/step: " + ", ".join(f"{k} {1e3 * v:.1f} ms ({v / step:.0%})" for k, v in med.items()))
    print(f"  achieved {out['flops_per_s_fwd_bwd'] / 1e9:.1f} GFLOP/s in forward+backward, "
          f"{out['flops_per_s_step'] / 1e9:.1f} GFLOP/s over the whole step; fp32 matmul peak {peak / 1e9:.1f} GFLOP/s "
          f"-> {out['flops_per_s_fwd_bwd'] / peak:.0%} / {out['flops_per_s_step'] / peak:.0%} of peak; "
          f"input pipeline {out['input_share']:.0%} of a step")
    return out


class _SimulatorClock:
    """Accumulates the time spent inside the simulator (the base env's ``_step``/``_reset``)."""

    def __init__(self, env):
        self.seconds = 0.0
        for name in ("_step", "_reset"):
            setattr(env, name, self._timed(getattr(env, name)))

    def _timed(self, fn):
        def timed_call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
        return timed_call


def bench_eval(args) -> dict:
    """What the policy adds to an evaluation env step, for both ways of running the backbone.

    The simulator's cost per step depends on where the arm is (contacts, what the
    cameras see; measured here from 12 to 50 ms on Lift), and an untrained policy drives
    the arm anywhere, so the policy's share is measured inside its own rollout: total
    time minus the time inside the simulator minus the bookkeeping a bare TorchRL
    rollout has anyway. It is set against a bare env step with random actions, which
    keep the arm in the workspace as an evaluated policy does. Runs alternate so a
    drifting machine affects all alike; figures are medians over the repeats.
    """
    from statistics import median

    from gap_rl.envs import make_env
    from gap_rl.loops.evaluate import policy_actor, policy_env

    backbone = backbone_from_config(CPU_BACKBONE)
    env = make_env(args.task, image_size=args.image_size)
    clock = _SimulatorClock(env)
    policy = _policy(args, backbone.out_channels, action_dim=env.action_spec.shape[-1]).eval()
    n = args.eval_steps
    # label -> (backbone in the env on every frame, render only the frames the actor reads)
    arms = {"encode_every_step": (True, False), "encode_at_replan": (False, False),
            "render_replan_frames": (False, True)}
    labels = tuple(arms)
    per_step = {label: {"total": [], "simulator": []} for label in (*labels, "bare")}

    def timed_rollout(label, run_env, actor):
        run_env.set_seed(0)
        clock.seconds = 0.0
        t0 = time.perf_counter()
        with torch.no_grad():
            run_env.rollout(n, actor, break_when_any_done=False)
        per_step[label]["total"].append((time.perf_counter() - t0) / n)
        per_step[label]["simulator"].append(clock.seconds / n)

    for _ in range(args.eval_repeats):
        timed_rollout("bare", env, None)  # random actions
        for label, (every_step, replan_frames_only) in arms.items():
            actor = policy_actor(policy, backbone, num_inference_steps=10, execute=8, seed=0,
                                 encode_every_step=every_step)
            env.render_frames = actor.frames_read if replan_frames_only else None
            timed_rollout(label, policy_env(env, policy, backbone, encode_every_step=every_step), actor)
        env.render_frames = None
    env.close()
    med = {label: {k: median(v) for k, v in d.items()} for label, d in per_step.items()}
    bare = med["bare"]["total"]
    bookkeeping = bare - med["bare"]["simulator"]
    out = {"repeats": args.eval_repeats, "steps": n, "bare_env_ms_per_step": 1e3 * bare,
           "bare_env_steps_per_s": 1 / bare, "rollout_bookkeeping_ms_per_step": 1e3 * bookkeeping}
    print(f"evaluation on {args.task} @{args.image_size}px, median of {args.eval_repeats} x {n} steps: bare env "
          f"(random actions) {1e3 * bare:.1f} ms/step, of which TorchRL bookkeeping {1e3 * bookkeeping:.1f} ms")
    for label in labels:
        total, sim = med[label]["total"], med[label]["simulator"]
        policy_s = total - sim - bookkeeping
        out[label] = {"ms_per_step": 1e3 * total, "simulator_ms_per_step": 1e3 * sim,
                      "policy_ms_per_step": 1e3 * policy_s, "policy_overhead": policy_s / bare}
        print(f"  {label.replace('_', ' '):>20}: {1e3 * total:5.1f} ms/step, policy {1e3 * policy_s:4.1f} ms/step "
              f"(adds {policy_s / bare:+.0%} to a bare env step; its own rollout spent {1e3 * sim:4.1f} ms/step "
              "in the simulator)")
    out["policy_overhead"] = out["encode_at_replan"]["policy_overhead"]
    # what `gap_rl.evaluate` runs by default, against rendering every frame
    out["render_replan_frames_speedup"] = med["encode_at_replan"]["total"] / med["render_replan_frames"]["total"]
    print(f"  rendering only the replan windows' frames: {out['render_replan_frames_speedup']:.2f}x "
          "the steps/s of rendering every frame")
    return out


STAGES = {"backbones": bench_backbones, "gap": bench_gap, "policy": bench_policy, "policy_flops": bench_policy_flops,
          "e2e": bench_e2e, "eval": bench_eval}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", nargs="+", choices=sorted(STAGES), default=list(STAGES))
    p.add_argument("--image-size", type=int, default=84)
    p.add_argument("--batch", type=int, default=32, help="images per backbone call")
    p.add_argument("--backbone-batches", type=int, default=3)
    p.add_argument("--train-steps", type=int, default=40)
    p.add_argument("--policy-batch", type=int, default=64)
    p.add_argument("--hidden", type=int, nargs="+", default=[64, 256], help="adapter widths to time (GAP)")
    p.add_argument("--policy-hidden", type=int, default=64, help="the policy's adapter width")
    p.add_argument("--down-dims", type=int, nargs="+", default=[64, 128, 256],
                   help="the policy U-Net's widths (default grid; the paper's: 256 512 1024)")
    p.add_argument("--feature-shape", type=int, nargs=3, default=[112, 11, 11], metavar=("C", "H", "W"),
                   help="policy_flops: cached feature map (default: Lite0 stride 16 at 168 px, the default grid)")
    p.add_argument("--e2e-backbone", default='{"name": "efficientnet_lite0", "input_size": 168, "out_stride": 16}',
                   help="e2e: the trained backbone's settings as JSON (default: the default grid's)")
    p.add_argument("--e2e-steps", type=int, default=2, help="e2e: timed steps (after one warm-up step)")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--length", type=int, default=60)
    p.add_argument("--task", default="lift")
    p.add_argument("--eval-steps", type=int, default=80)
    p.add_argument("--eval-repeats", type=int, default=3)
    p.add_argument("--json", help="also write the figures here")
    args = p.parse_args(argv)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} cores; "
          "backbones randomly initialised (speed only)")
    results = {name: STAGES[name](args) for name in args.only}
    if args.json:
        from gap_rl.atomic import atomic_write_json

        atomic_write_json(args.json, {"results": results, "argv": sys.argv[1:], "torch": torch.__version__,
                                      "threads": torch.get_num_threads(),
                                      "backbone_weights": "random-init (speed does not depend on them)"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
