from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.modules.tensordict_module.actors import MultiStepActorWrapper

from gap_rl.models.unet1d import select_modulations
from gap_rl.policy.model import DiffusionPolicy
from gap_rl.policy.schedulers import inference_scheduler, training_scheduler
from gap_rl.transforms import VFMEncoder


class DiffusionChunkActor(TensorDictModuleBase):
    """Samples a normalised action chunk by reverse diffusion and writes ``"action_chunk"``.

    Reads the observation window the policy was trained on (``(cam, features)``
    ``[..., history, C, h, w]`` and ``"observation"`` ``[..., history, D]``; an env
    without batch dims is handled). The chunk is ``[..., horizon, A]`` in env units,
    clipped to [-1, 1].

    With ``encoder`` (a frozen :class:`~gap_rl.transforms.VFMEncoder` writing the
    policy's feature key), the actor reads the camera images' history instead and
    encodes it itself. Inside :func:`receding_horizon_actor` the backbone then runs only
    when the actor replans (history 2, replan every 8 steps: 4 images per 8 steps rather
    than 16 when the env encodes every frame), with the same actions.
    """

    def __init__(
        self,
        policy: DiffusionPolicy,
        *,
        num_inference_steps: int = 10,
        scheduler: str = "ddim",
        num_train_timesteps: int = 100,
        seed: int | None = None,
        encoder: VFMEncoder | None = None,
    ):
        super().__init__()
        self.policy = policy
        self.encoder = encoder
        self.scheduler = inference_scheduler(training_scheduler(num_train_timesteps), scheduler)
        self.num_inference_steps = num_inference_steps
        enc = policy.encoder
        if encoder is None:
            self.in_keys = [(cam, enc.in_key) for cam in enc.cameras] + [enc.proprio_key]
        else:
            wanted = [(cam, enc.in_key) for cam in enc.cameras]
            if list(encoder.out_keys) != wanted:
                raise ValueError(f"DiffusionChunkActor: the encoder writes {encoder.out_keys}, the policy reads {wanted}")
            self.in_keys = list(encoder.in_keys) + [enc.proprio_key]
        self.out_keys = ["action_chunk"]
        self.generator = torch.Generator().manual_seed(seed) if seed is not None else None

    def sample(self, td: TensorDictBase) -> torch.Tensor:
        """Action chunk ``[B, horizon, A]`` for observation windows ``td`` with batch ``[B]``."""
        with torch.inference_mode():
            if self.encoder is not None:  # features go to a shallow copy, not into the caller's data
                td = self.encoder(td.copy())
            chunk = self._denoise_chunk(td)
        return chunk.clone()  # an ordinary tensor again: inference tensors refuse later in-place use

    def _denoise_chunk(self, td: TensorDictBase) -> torch.Tensor:
        cond = self.policy.condition(td)
        batch = cond.shape[0]
        shape = (batch, self.policy.horizon, self.policy.action_dim)
        x = torch.randn(shape, generator=self.generator).to(cond.device)
        self.scheduler.set_timesteps(self.num_inference_steps)
        timesteps = self.scheduler.timesteps
        # FiLM inputs of all denoising steps in one batched pass (row i*batch + b: step i, sample b)
        unet = self.policy.unet
        mods = unet.modulations(timesteps.to(cond.device).repeat_interleave(batch), cond.repeat(len(timesteps), 1))
        for i, t in enumerate(timesteps):
            eps = unet(x, t, cond, modulations=select_modulations(mods, i, batch))
            x = self.scheduler.step(eps, t, x, generator=self.generator).prev_sample
        return self.policy.action_normalizer.denormalize(x).clamp(-1.0, 1.0)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        unbatched = tensordict.batch_dims == 0
        td = tensordict.unsqueeze(0) if unbatched else tensordict.reshape(-1)
        chunk = self.sample(td)
        if unbatched:
            chunk = chunk.squeeze(0)
        else:
            chunk = chunk.reshape(*tensordict.batch_size, *chunk.shape[1:])
        tensordict.set("action_chunk", chunk)
        return tensordict


class RecedingHorizonActor(MultiStepActorWrapper):
    """TorchRL's ``MultiStepActorWrapper`` that also serves envs without batch dims.

    The wrapper selects the samples to replan with a boolean index, which gives an
    unbatched env's TensorDict a batch dim of 1 and then fails its chunk-shape check;
    simulator envs here are unbatched, so such inputs are lifted to batch [1] and back.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims:
            return super().forward(tensordict)
        lifted = super().forward(tensordict.unsqueeze(0))
        tensordict.update(lifted.squeeze(0))
        return tensordict


def receding_horizon_actor(actor: DiffusionChunkActor, execute: int = 8) -> RecedingHorizonActor:
    """Run the first ``execute`` actions of each chunk, then replan (Diffusion Policy's default 8 of 16).

    The env needs an ``InitTracker`` so chunks restart with each episode.
    """
    return RecedingHorizonActor(
        actor, n_steps=actor.policy.horizon, replan_interval=execute, chunk_keys=["action_chunk"],
        action_keys=["action"],
    )
