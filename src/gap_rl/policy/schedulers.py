"""Noise schedules from diffusers, with the Diffusion Policy defaults.

diffusers keeps a schedule's tables as host tensors and moves them to the samples'
device when used; they are built under an explicit host device so that holds whatever
torch's default device is.
"""

from __future__ import annotations

from diffusers import DDIMScheduler, DDPMScheduler

from gap_rl.devices import on_host


def training_scheduler(num_train_timesteps: int = 100) -> DDPMScheduler:
    with on_host():
        return DDPMScheduler(
            num_train_timesteps=num_train_timesteps,
            beta_schedule="squaredcos_cap_v2",
            clip_sample=True,
            prediction_type="epsilon",
        )


def inference_scheduler(train: DDPMScheduler, kind: str = "ddim"):
    """DDIM (few steps) or DDPM sharing the training schedule's betas."""
    with on_host():
        if kind == "ddim":
            return DDIMScheduler.from_config(train.config)
        if kind == "ddpm":
            return DDPMScheduler.from_config(train.config)
    raise ValueError(f"inference scheduler must be 'ddim' or 'ddpm', got {kind!r}")
