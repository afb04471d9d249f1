"""Noise schedules from diffusers, with the Diffusion Policy defaults."""

from __future__ import annotations

from diffusers import DDIMScheduler, DDPMScheduler


def training_scheduler(num_train_timesteps: int = 100) -> DDPMScheduler:
    return DDPMScheduler(
        num_train_timesteps=num_train_timesteps,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=True,
        prediction_type="epsilon",
    )


def inference_scheduler(train: DDPMScheduler, kind: str = "ddim"):
    """DDIM (few steps) or DDPM sharing the training schedule's betas."""
    if kind == "ddim":
        return DDIMScheduler.from_config(train.config)
    if kind == "ddpm":
        return DDPMScheduler.from_config(train.config)
    raise ValueError(f"inference scheduler must be 'ddim' or 'ddpm', got {kind!r}")
