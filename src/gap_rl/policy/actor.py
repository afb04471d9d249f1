from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.modules.tensordict_module.actors import MultiStepActorWrapper

from gap_rl.devices import module_device
from gap_rl.models.unet1d import select_modulations
from gap_rl.policy.model import DiffusionPolicy
from gap_rl.policy.schedulers import inference_scheduler, training_scheduler
from gap_rl.transforms import VFMEncoder

#: which env of a batch a row of the actor's input comes from (set by :class:`RecedingHorizonActor`)
ENV_INDEX_KEY = "env_index"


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

    The policy runs on its own device: the observations are moved there and the chunk
    comes back on the observations' device (the env's). The initial noise of env ``j``'s
    chunks comes from that env's own host generator, seeded by :meth:`reset_noise` with
    the episode's seed (without a call, ``seed + j``): an episode's actions then depend
    on its seed only, not on the episodes before it nor on the device.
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
        self.seed = seed
        self._generators: list[torch.Generator] | None = None

    def reset_noise(self, seeds: Sequence[int]) -> None:
        """Give env ``j`` of the batch a fresh noise generator seeded with ``seeds[j]``."""
        self._generators = [torch.Generator(device="cpu").manual_seed(int(s)) for s in seeds]

    def _generators_for(self, rows: list[int]) -> list[torch.Generator] | None:
        if self._generators is None:
            if self.seed is None:
                return None
            self.reset_noise([self.seed + j for j in range(max(rows) + 1)])
        if max(rows) >= len(self._generators):
            raise IndexError(f"DiffusionChunkActor: env {max(rows)} of the batch has no noise generator; "
                             f"reset_noise gave {len(self._generators)}")
        return [self._generators[j] for j in rows]

    def sample(self, td: TensorDictBase) -> torch.Tensor:
        """Action chunk ``[B, horizon, A]`` for observation windows ``td`` with batch ``[B]``,
        on ``td``'s device."""
        rows = td.get(ENV_INDEX_KEY, None)
        rows = list(range(td.shape[0])) if rows is None else rows.reshape(-1).tolist()
        back_to = td.get(self.in_keys[-1]).device  # the proprio entry: where the env's data lives
        device = module_device(self.policy)
        with torch.inference_mode():
            # a new TensorDict on the policy's device: features never go into the caller's data
            # plus the cameras' joined outputs when the env pipeline already wrote them
            # (KeypointEncoder + CatKeypoints), which the policy then reads instead
            joined = self.policy.encoder.out_key
            td = td.select(*self.in_keys, *([joined] if joined in td.keys() else [])).to(device, non_blocking=True)
            if self.encoder is not None:
                td = self.encoder(td)
            chunk = self._denoise_chunk(td, self._generators_for(rows))
        return chunk.to(back_to).clone()  # an ordinary tensor again: inference tensors refuse later in-place use

    def _denoise_chunk(self, td: TensorDictBase, generators: list[torch.Generator] | None) -> torch.Tensor:
        cond = self.policy.condition(td)
        batch = cond.shape[0]
        shape = (self.policy.horizon, self.policy.action_dim)
        if generators is None:
            x = torch.randn((batch, *shape), device=cond.device)
        else:  # drawn on the host: the same noise on every device
            x = torch.stack([torch.randn(shape, generator=g, device="cpu") for g in generators]).to(cond.device)
        self.scheduler.set_timesteps(self.num_inference_steps)
        timesteps = self.scheduler.timesteps
        # FiLM inputs of all denoising steps in one batched pass (row i*batch + b: step i, sample b)
        unet = self.policy.unet
        mods = unet.modulations(timesteps.to(cond.device).repeat_interleave(batch), cond.repeat(len(timesteps), 1))
        for i, t in enumerate(timesteps):
            eps = unet(x, t, cond, modulations=select_modulations(mods, i, batch))
            x = self.scheduler.step(eps, t, x, generator=generators).prev_sample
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


@dataclass(frozen=True)
class ReplanFrames:
    """Which frames of an episode a receding-horizon actor reads: ``frames(t)`` is True for
    the frame after step ``t`` (``t = 0``: the reset frame) when an observation window the
    actor replans from contains it.

    The actor replans at frames ``0, every, 2 * every, ...`` (TorchRL's
    ``MultiStepActorWrapper`` with ``replan_interval=every``, restarted by ``InitTracker``
    at each reset) from the last ``history`` frames; before frame 0 the history repeats the
    reset frame. An env given this schedule (``SimTaskEnv.render_frames``) renders only
    these frames, the same actions for a fraction ``history / every`` of the rendering.
    """

    every: int
    history: int

    def __post_init__(self):
        if self.every < 1 or self.history < 1:
            raise ValueError(f"ReplanFrames: every and history must be >= 1, got every={self.every}, "
                             f"history={self.history}")

    def __call__(self, t: int) -> bool:
        phase = t % self.every
        return phase == 0 or phase > self.every - self.history


class RecedingHorizonActor(MultiStepActorWrapper):
    """TorchRL's ``MultiStepActorWrapper`` that also serves envs without batch dims and
    tells the chunk actor which env each replanned row is.

    The wrapper selects the samples to replan with a boolean index, which gives an
    unbatched env's TensorDict a batch dim of 1 and then fails its chunk-shape check;
    single simulator envs are unbatched, so such inputs are lifted to batch [1] and back.
    The selection also loses the rows' positions, so ``ENV_INDEX_KEY`` carries them
    through it (the chunk actor picks each env's noise generator by it) and is removed
    afterwards.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not tensordict.batch_dims:
            lifted = self.forward(tensordict.unsqueeze(0))
            tensordict.update(lifted.squeeze(0))
            return tensordict
        index = torch.arange(tensordict.numel(), device=tensordict.device or "cpu")
        tensordict.set(ENV_INDEX_KEY, index.reshape(tensordict.batch_size))
        try:
            return super().forward(tensordict)
        finally:
            tensordict.del_(ENV_INDEX_KEY)

    def reset_noise(self, seeds: Sequence[int]) -> None:
        """See :meth:`DiffusionChunkActor.reset_noise`."""
        self.actor.reset_noise(seeds)

    @property
    def frames_read(self) -> ReplanFrames:
        """The frames this actor's replans read (see :class:`ReplanFrames`)."""
        return ReplanFrames(every=self.replan_interval, history=self.actor.policy.encoder.history)


def receding_horizon_actor(actor: DiffusionChunkActor, execute: int = 8) -> RecedingHorizonActor:
    """Run the first ``execute`` actions of each chunk, then replan (Diffusion Policy's default 8 of 16).

    The env needs an ``InitTracker`` so chunks restart with each episode.
    """
    return RecedingHorizonActor(
        actor, n_steps=actor.policy.horizon, replan_interval=execute, chunk_keys=["action_chunk"],
        action_keys=["action"],
    )
