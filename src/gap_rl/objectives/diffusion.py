"""Diffusion Policy's noise-prediction objective as a TorchRL loss module."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from gap_rl.policy.model import DiffusionPolicy
from gap_rl.policy.schedulers import training_scheduler


class DiffusionPolicyLoss(LossModule):
    """``loss_diffusion = E ||eps - eps_theta(a^(k), k, E(o))||^2`` over unpadded chunk steps.

    Expects samples with observation windows ``[B, history, ...]``, the demo action
    chunk ``[B, horizon, A]`` (unnormalised) and optionally a bool pad mask
    ``[B, horizon]`` (padded steps carry no loss).
    """

    @dataclass
    class _AcceptedKeys:
        """Attributes:
        action: the demonstration action chunk. Defaults to ``"action"``.
        action_is_pad: bool mask of padded chunk steps. Defaults to ``"action_is_pad"``.
        """

        action: NestedKey = "action"
        action_is_pad: NestedKey = "action_is_pad"

    default_keys = _AcceptedKeys

    def __init__(self, policy: DiffusionPolicy, *, num_train_timesteps: int = 100):
        super().__init__()
        self.policy = policy
        self.noise_scheduler = training_scheduler(num_train_timesteps)

    @property
    def in_keys(self) -> list[NestedKey]:
        enc = self.policy.encoder
        return [(cam, enc.in_key) for cam in enc.cameras] + [enc.proprio_key, self.tensor_keys.action]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(self.tensor_keys.action)
        if actions.dim() != 3 or actions.shape[1:] != (self.policy.horizon, self.policy.action_dim):
            raise ValueError(
                f"DiffusionPolicyLoss: {self.tensor_keys.action!r} must be [B, {self.policy.horizon}, "
                f"{self.policy.action_dim}], got {tuple(actions.shape)}"
            )
        clean = self.policy.action_normalizer.normalize(actions)
        noise = torch.randn_like(clean)
        steps = torch.randint(
            0, self.noise_scheduler.config.num_train_timesteps, (clean.shape[0],), device=clean.device
        )
        noisy = self.noise_scheduler.add_noise(clean, noise, steps)
        predicted = self.policy.denoise(noisy, steps, self.policy.condition(tensordict))
        error = (predicted - noise).pow(2).mean(-1)  # [B, horizon]
        pad = tensordict.get(self.tensor_keys.action_is_pad, None)
        if pad is not None:
            keep = (~pad).to(error.dtype)
            loss = (error * keep).sum() / keep.sum().clamp_min(1.0)
        else:
            loss = error.mean()
        return TensorDict({"loss_diffusion": loss}, batch_size=[])
