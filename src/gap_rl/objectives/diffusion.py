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
        """Maintains default values for all configurable tensordict keys.

        Attributes:
            camera_input: the leaf read under each camera, ``(cam, camera_input)``:
                features ``[B, history, C, h, w]`` (or frames for ``e2e``). Defaults to
                the policy encoder's own key (``"features"`` / ``"pixels"``).
            proprio: proprioception ``[B, history, D]``. Defaults to ``"observation"``.
            action: the demonstration action chunk. Defaults to ``"action"``.
            action_is_pad: bool mask of padded chunk steps. Defaults to ``"action_is_pad"``.
        """

        camera_input: NestedKey = "features"
        proprio: NestedKey = "observation"
        action: NestedKey = "action"
        action_is_pad: NestedKey = "action_is_pad"

    default_keys = _AcceptedKeys
    out_keys = ["loss_diffusion"]

    def __init__(self, policy: DiffusionPolicy, *, num_train_timesteps: int = 100):
        super().__init__()
        self.policy = policy
        self.noise_scheduler = training_scheduler(num_train_timesteps)
        enc = policy.encoder
        self.set_keys(camera_input=enc.in_key, proprio=enc.proprio_key)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [(cam, keys.camera_input) for cam in self.policy.encoder.cameras] + [keys.proprio, keys.action]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator

    def _policy_inputs(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The batch under the keys the policy's encoder reads (renamed by ``set_keys``)."""
        enc, keys = self.policy.encoder, self.tensor_keys
        if keys.camera_input == enc.in_key and keys.proprio == enc.proprio_key:
            return tensordict
        out = TensorDict({(cam, enc.in_key): tensordict.get((cam, keys.camera_input)) for cam in enc.cameras},
                         batch_size=tensordict.batch_size)
        out.set(enc.proprio_key, tensordict.get(keys.proprio))
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(self.tensor_keys.action)
        if actions.dim() != 3 or actions.shape[1:] != (self.policy.horizon, self.policy.action_dim):
            raise ValueError(
                f"DiffusionPolicyLoss: {self.tensor_keys.action!r} must be [B, {self.policy.horizon}, "
                f"{self.policy.action_dim}], got {tuple(actions.shape)}"
            )
        missing = [k for k in self.in_keys if k not in tensordict.keys(include_nested=True)]
        if missing:
            raise KeyError(f"DiffusionPolicyLoss: the batch has no {missing}; it has "
                           f"{sorted(map(str, tensordict.keys(include_nested=True, leaves_only=True)))}")
        clean = self.policy.action_normalizer.normalize(actions)
        noise = torch.randn_like(clean)
        steps = torch.randint(
            0, self.noise_scheduler.config.num_train_timesteps, (clean.shape[0],), device=clean.device
        )
        noisy = self.noise_scheduler.add_noise(clean, noise, steps)
        predicted = self.policy.denoise(noisy, steps, self.policy.condition(self._policy_inputs(tensordict)))
        error = (predicted - noise).pow(2).mean(-1)  # [B, horizon]
        pad = tensordict.get(self.tensor_keys.action_is_pad, None)
        if pad is not None:
            keep = (~pad).to(error.dtype)
            loss = (error * keep).sum() / keep.sum().clamp_min(1.0)
        else:
            loss = error.mean()
        return TensorDict({"loss_diffusion": loss}, batch_size=[])
