"""One optimisation loop for every stage: GAP pretraining and policy training.

The loss is a TorchRL ``LossModule``; its ``loss_*`` entries are summed. Batches come
from a TorchRL replay buffer and are moved to ``device`` (a no-op when the buffer keeps
its storage there). The loop checkpoints every ``checkpoint_every`` steps and
resumes from the last checkpoint, restoring RNG states so a killed run finishes with
the same weights as an unbroken one. With a logger, each logged step also logs
``<desc>/wall_time`` (Unix seconds when it was logged), from which a run's speed and time
left are read while it trains (``gap_rl.grid.runner.run_progress``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule
from tqdm.auto import tqdm

from gap_rl.devices import resolve_device
from gap_rl.loops.checkpoint import load_checkpoint, save_checkpoint
from gap_rl.loops.ema import EMA


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or infinite; training stops rather than corrupting the weights."""


@dataclass
class FitConfig:
    steps: int
    lr: float = 3e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 0
    grad_clip: float | None = 1.0
    checkpoint_every: int = 500
    log_every: int = 50
    ema_decay: float | None = None  # None: no EMA
    seed: int = 0
    # steps at which ``snapshot`` is called with the EMA (or, without EMA, the trained)
    # module: the checkpoints a training-steps curve evaluates
    snapshot_at: tuple[int, ...] = ()
    # length of the cosine decay (None: ``steps``). Longer than ``steps``, the run is the
    # first ``steps`` of a longer schedule, as a snapshot of a training-steps curve is
    schedule_steps: int | None = None

    def __post_init__(self):
        if self.schedule_steps is not None and self.schedule_steps < self.steps:
            raise ValueError(f"schedule_steps ({self.schedule_steps}) must be at least steps ({self.steps})")


def _cosine_with_warmup(cfg: FitConfig) -> Callable[[int], float]:
    def factor(step: int) -> float:
        if step < cfg.warmup_steps:
            return (step + 1) / cfg.warmup_steps
        length = cfg.schedule_steps or cfg.steps
        progress = (step - cfg.warmup_steps) / max(1, length - cfg.warmup_steps)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))

    return factor


def _buffer_rng(buffer) -> torch.Generator | None:
    # TorchRL keeps a replay buffer's own generator as ``_rng`` (set via ``set_rng``).
    return getattr(buffer, "_rng", None)


def fit(
    loss_module: LossModule,
    buffer,
    cfg: FitConfig,
    run_dir: str | Path,
    *,
    logger=None,
    desc: str = "train",
    prepare: Callable[[TensorDictBase], TensorDictBase] | None = None,
    stop_after: int | None = None,
    snapshot: Callable[[int, torch.nn.Module], None] | None = None,
    device: torch.device | str | None = None,
) -> dict:
    """Optimise ``loss_module`` for ``cfg.steps`` steps; returns a summary dict.

    ``prepare`` maps a sampled batch before the loss (e.g. dtype casts). ``stop_after``
    ends the call early after that many steps of this call (used to test resuming).
    ``snapshot(step, module)`` runs at each step of ``cfg.snapshot_at`` before that
    step's checkpoint, so a resumed run never misses one; its time is the summary's
    ``snapshot_seconds``, not part of ``seconds`` and ``steps_per_second``.
    The EMA (when enabled) averages ``loss_module``'s parameters; find it in the
    returned ``"ema"`` entry. ``device`` (default ``"auto"``): ``loss_module`` is moved
    there (in place) and trains there.
    """
    device = resolve_device(device)
    loss_module.to(device)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    params = [p for p in loss_module.parameters() if p.requires_grad]
    if not params:
        raise ValueError("the loss module has no trainable parameters")
    # the fused kernel updates all parameters in one pass (13% of a CPU policy step saved)
    optim = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    sched = torch.optim.lr_scheduler.LambdaLR(optim, _cosine_with_warmup(cfg))
    ema = EMA(loss_module, cfg.ema_decay) if cfg.ema_decay else None
    rng = _buffer_rng(buffer)

    start = 0
    state = load_checkpoint(run_dir)
    if state is not None:
        loss_module.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        sched.load_state_dict(state["sched"])
        if ema is not None:
            ema.load_state_dict(state["ema"])
        torch.set_rng_state(state["torch_rng"])
        if device.type == "cuda" and "cuda_rng" in state:  # the loss draws its noise there
            torch.cuda.set_rng_state(state["cuda_rng"], device)
        if rng is not None and "buffer_rng" in state:
            rng.set_state(state["buffer_rng"])
        start = int(state["step"])
    else:
        torch.manual_seed(cfg.seed)

    def checkpoint(step: int) -> None:
        payload = {
            "model": loss_module.state_dict(), "optim": optim.state_dict(), "sched": sched.state_dict(),
            "step": step, "torch_rng": torch.get_rng_state(),
        }
        if device.type == "cuda":
            payload["cuda_rng"] = torch.cuda.get_rng_state(device)
        if ema is not None:
            payload["ema"] = ema.state_dict()
        if rng is not None:
            payload["buffer_rng"] = rng.get_state()
        save_checkpoint(run_dir, payload)

    loss_module.train()
    last = {}
    t0 = time.perf_counter()
    in_snapshots = 0.0  # the snapshot callbacks' time (an evaluation the training waits for), not training's
    end = cfg.steps if stop_after is None else min(cfg.steps, start + stop_after)
    bar = tqdm(range(start, end), desc=desc, initial=start, total=cfg.steps, unit="step", dynamic_ncols=True)
    for step in bar:
        batch = buffer.sample().to(device, non_blocking=True)
        if prepare is not None:
            batch = prepare(batch)
        losses = loss_module(batch)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        if not torch.isfinite(total):
            raise NonFiniteLossError(
                f"{desc}: non-finite loss at step {step}: "
                + ", ".join(f"{k}={float(v.detach()):.4g}" for k, v in losses.items() if v.numel() == 1)
            )
        optim.zero_grad(set_to_none=True)
        total.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        optim.step()
        sched.step()
        if ema is not None:
            ema.update(loss_module)
        done = step + 1
        if done % cfg.log_every == 0 or done == cfg.steps:
            last = {k: float(v.detach()) for k, v in losses.items() if v.numel() == 1}
            last["loss"] = float(total.detach())
            last["lr"] = sched.get_last_lr()[0]
            bar.set_postfix(loss=f"{last['loss']:.4f}")
            if logger is not None:
                for k, v in last.items():
                    logger.log_scalar(f"{desc}/{k}", v, step=done)
                logger.log_scalar(f"{desc}/wall_time", time.time(), step=done)
        if snapshot is not None and done in cfg.snapshot_at:
            t_snapshot = time.perf_counter()
            snapshot(done, ema.averaged if ema is not None else loss_module)
            in_snapshots += time.perf_counter() - t_snapshot
        if done % cfg.checkpoint_every == 0 or done == cfg.steps or done in cfg.snapshot_at:
            checkpoint(done)
    bar.close()
    steps_run = end - start
    elapsed = time.perf_counter() - t0 - in_snapshots
    return {
        "steps": end, "finished": end >= cfg.steps, "last": last, "ema": ema,
        "seconds": elapsed, "snapshot_seconds": in_snapshots,
        "steps_per_second": steps_run / elapsed if elapsed > 0 and steps_run else None,
    }
