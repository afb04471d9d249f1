"""Few-demo Diffusion Policy training on stored (or cached-feature) windows."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import torch
from tensordict import TensorDictBase

from gap_rl.config import TrainConfig
from gap_rl.data import make_sequence_buffer
from gap_rl.devices import resolve_device
from gap_rl.loops.datasets import features_as_float
from gap_rl.loops.fit import FitConfig, fit
from gap_rl.objectives.diffusion import DiffusionPolicyLoss
from gap_rl.policy import DiffusionPolicy
from gap_rl.policy.io import save_policy_weights


SNAPSHOT_DIR = "snapshots"


def snapshot_path(out_dir: str | Path, step: int) -> Path:
    return Path(out_dir) / SNAPSHOT_DIR / f"step_{int(step):07d}.safetensors"


def train_policy(
    episodes: Sequence[TensorDictBase],
    policy: DiffusionPolicy,
    out_dir: str | Path,
    cfg: TrainConfig,
    *,
    seed: int = 0,
    logger=None,
    stop_after: int | None = None,
    device: torch.device | str | None = None,
    on_snapshot: Callable[[int, DiffusionPolicy], None] | None = None,
) -> dict:
    """Fit the normalisers on the demos, then train with ``DiffusionPolicyLoss`` on ``device``
    (default ``"auto"``; ``policy`` is moved there in place). ``cfg`` is the run config's
    ``train`` section (its defaults are the grid's); ``seed`` orders the batches and the noise.
    EMA weights are kept at ``cfg.snapshot_at`` steps (``snapshots/``); ``on_snapshot(step,
    policy)`` is then called with the EMA policy of that step (training resumes when it returns).

    Returns a summary with the EMA policy under ``"ema_policy"`` (when finished).
    """
    device = resolve_device(device)
    enc = policy.encoder
    policy.action_normalizer.fit(torch.cat([ep.get("action") for ep in episodes]))
    policy.proprio_normalizer.fit(torch.cat([ep.get(enc.proprio_key) for ep in episodes]))
    keys = [(cam, enc.in_key) for cam in enc.cameras] + [enc.proprio_key]
    buffer = make_sequence_buffer(
        episodes, history=enc.history, horizon=policy.horizon, batch_size=cfg.batch_size, keys=keys, seed=seed,
        device=device,
    )
    loss = DiffusionPolicyLoss(policy)
    steps = cfg.resolve_steps(sum(ep.batch_size[0] for ep in episodes))
    fit_cfg = FitConfig(
        steps=steps, lr=cfg.lr, weight_decay=cfg.weight_decay, warmup_steps=min(cfg.warmup_steps, steps // 10),
        checkpoint_every=cfg.checkpoint_every, ema_decay=cfg.ema_decay, seed=seed, log_every=min(50, steps),
        snapshot_at=tuple(cfg.snapshots(steps)), schedule_steps=cfg.schedule_steps,
    )

    def snapshot(step: int, module) -> None:
        save_policy_weights(snapshot_path(out_dir, step), module.policy)
        if on_snapshot is not None:
            on_snapshot(step, module.policy)

    result = fit(loss, buffer, fit_cfg, Path(out_dir) / "train", logger=logger, desc="policy",
                 prepare=(lambda b: features_as_float(b, enc.cameras)) if enc.in_key == "features" else None,
                 stop_after=stop_after, snapshot=snapshot, device=device)
    summary = {"config": {**asdict(cfg), "seed": seed, "resolved_steps": steps},
               "fit": {k: v for k, v in result.items() if k != "ema"}}
    if result["finished"] and result["ema"] is not None:
        summary["ema_policy"] = result["ema"].averaged.policy
    return summary
