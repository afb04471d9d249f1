"""Policy rollouts in the simulator: the pipeline a user would compose by hand."""

from __future__ import annotations

import functools
import time

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase, InitTracker, ParallelEnv, SerialEnv, TransformedEnv
from tqdm.auto import tqdm

from gap_rl.config import EvalConfig, PolicyConfig
from gap_rl.devices import device_record, resolve_device
from gap_rl.envs.base import SimTaskEnv
from gap_rl.envs.stages import stage_flags
from gap_rl.models.backbones import Backbone
from gap_rl.policy import DiffusionPolicy
from gap_rl.policy.actor import DiffusionChunkActor, RecedingHorizonActor, ReplanFrames, receding_horizon_actor
from gap_rl.transforms import KeypointEncoder, VFMEncoder
from gap_rl.transforms.keypoints import KEYPOINTS, cat_cameras
from gap_rl.transforms.history import frame_history


def policy_env(base_env, policy: DiffusionPolicy, backbone: Backbone | None, *, keep_pixels: bool = False,
               encode_every_step: bool = True) -> TransformedEnv:
    """``TransformedEnv(env, InitTracker ▸ VFMEncoder ▸ KeypointEncoder ▸ CatKeypoints ▸ history)``.

    The policy's own adapters run in the env and the policy reads the joined keypoints
    (or pooled vectors) the pipeline writes. ``backbone=None`` for end-to-end policies,
    which read the frames themselves. ``keep_pixels`` keeps the camera images in the
    rollout (for videos). ``encode_every_step=False`` leaves the backbone and adapters out:
    the history is kept on the camera images and the actor encodes it
    (:func:`policy_actor` with the same flag).
    """
    enc = policy.encoder
    steps = [InitTracker()]
    history = [((cam, enc.in_key), 3) for cam in enc.cameras]
    if enc.in_key == "features":
        if backbone is None:
            raise ValueError("a policy on features needs the frozen backbone")
        if encode_every_step:
            steps += [VFMEncoder(backbone, enc.cameras, keep_pixels=keep_pixels),
                      KeypointEncoder(dict(enc.poolers), out_key=enc.out_key), cat_cameras(enc.cameras, enc.out_key)]
            history = [(enc.out_key, 2 if enc.out_key == KEYPOINTS else 1)]
        else:
            history = [((cam, "pixels"), 3) for cam in enc.cameras]
    steps.append(frame_history(history + [(enc.proprio_key, 1)], enc.history))
    return TransformedEnv(base_env, Compose(*steps))


def policy_actor(policy: DiffusionPolicy, backbone: Backbone | None, *, num_inference_steps: int = 10,
                 execute: int = 8, seed: int | None = None, encode_every_step: bool = True) -> RecedingHorizonActor:
    """The receding-horizon actor matching :func:`policy_env` with the same ``encode_every_step``."""
    encoder = None
    if policy.encoder.in_key == "features" and not encode_every_step:
        if backbone is None:
            raise ValueError("a policy on features needs the frozen backbone")
        encoder = VFMEncoder(backbone, policy.encoder.cameras, out_key=policy.encoder.in_key)
    chunk_actor = DiffusionChunkActor(policy, num_inference_steps=num_inference_steps, seed=seed, encoder=encoder)
    return receding_horizon_actor(chunk_actor, execute=execute)


def _rendering_only(frames: ReplanFrames | None, env: EnvBase) -> EnvBase:
    """``env`` set to render only ``frames`` (when it is a :class:`SimTaskEnv`)."""
    if isinstance(env, SimTaskEnv):
        env.render_frames = frames
    return env


def _built_rendering_only(factory, frames: ReplanFrames | None) -> EnvBase:
    return _rendering_only(frames, factory())


def _episode_env(env_or_factory, cfg: EvalConfig, frames: ReplanFrames | None) -> tuple[EnvBase, bool]:
    """The base env the episodes run in, rendering only ``frames`` (None: all), and whether
    this module built it (and closes it)."""
    if isinstance(env_or_factory, EnvBase):
        if cfg.num_envs != 1:
            raise ValueError(f"num_envs={cfg.num_envs} needs a function building one env "
                             f"(e.g. functools.partial(make_env, task, ...)), got the env {env_or_factory!r}")
        return _rendering_only(frames, env_or_factory), False
    if not callable(env_or_factory):
        raise TypeError(f"evaluate_policy: expected an env or a function building one, got {env_or_factory!r}")
    if cfg.num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {cfg.num_envs}")
    factory = functools.partial(_built_rendering_only, env_or_factory, frames)  # picklable for ParallelEnv
    if cfg.num_envs == 1:
        return factory(), True
    batched = ParallelEnv if cfg.parallel_envs else SerialEnv
    return batched(min(cfg.num_envs, cfg.episodes), factory), True


def _max_steps(base_env, cfg: EvalConfig) -> int:
    limit = cfg.max_episode_steps or getattr(base_env, "max_episode_steps", 400)
    return max(limit) if isinstance(limit, (list, tuple)) else int(limit)  # a batched env lists its envs'


def _stage_names(base_env) -> tuple[str, ...]:
    """The keys under the env's ``"stages"`` (:mod:`gap_rl.envs.stages`), in order; ``()`` for none."""
    spec = base_env.observation_spec
    return tuple(spec["stages"].keys()) if "stages" in spec.keys() else ()


def _serial_episodes(env, actor, cfg: EvalConfig, max_steps: int):
    """Episode ``i`` in the one env, seeded ``cfg.seed + i``: yields ``(i, rollout [T])``."""
    for i in range(cfg.episodes):
        seed = cfg.seed + i
        env.set_seed(seed)
        actor.reset_noise([seed])
        with torch.no_grad():
            yield i, env.rollout(max_steps, actor, break_when_any_done=True)


def _wave_rollout(env, actor, max_steps: int) -> TensorDictBase:
    """Step every env of the batched ``env`` until each has been done once (at most
    ``max_steps`` steps): a TensorDict ``[n, T]``.

    An env done before the others is reset by TorchRL and keeps stepping; the caller
    drops what follows its done step. (TorchRL's partial steps, which would leave it
    alone, feed already-stacked frames back into ``CatFrames`` on a batched env and fail
    there in torchrl 0.15.)
    """
    td = env.reset()
    steps, finished = [], torch.zeros(env.batch_size.numel(), dtype=torch.bool)
    for t in range(max_steps):
        td = actor(td)
        if t == max_steps - 1:
            steps.append(env.step(td))
            break
        stepped, td = env.step_and_maybe_reset(td)
        steps.append(stepped)
        finished |= stepped["next", "done"].reshape(len(finished), -1).any(-1).cpu()
        if finished.all():
            break
    return torch.stack(steps, dim=env.batch_dims)


def _batched_episodes(env, actor, cfg: EvalConfig, max_steps: int):
    """Waves of ``n`` episodes in the ``n`` envs of a batched env: env ``j`` of the wave that
    starts at episode ``w`` runs episode ``w + j`` with seed ``cfg.seed + w + j``.
    Yields ``(i, rollout [T_i])`` per episode, as the serial path does."""
    n = env.batch_size.numel()
    for first in range(0, cfg.episodes, n):
        seeds = [cfg.seed + first + j for j in range(n)]
        following = env.set_seed(seeds[0])
        if following != seeds[0] + n:
            raise ValueError(
                f"batched evaluation seeds env j with seed + j, which needs each env's set_seed(s) to return "
                f"s + 1 (SimTaskEnv does); set_seed({seeds[0]}) over {n} envs returned {following!r}")
        actor.reset_noise(seeds)
        with torch.no_grad():
            rollout = _wave_rollout(env, actor, max_steps)
        for j in range(min(n, cfg.episodes - first)):
            done = rollout["next", "done"][j].reshape(rollout.shape[-1], -1).any(-1)
            length = int(done.nonzero()[0, 0]) + 1 if done.any() else rollout.shape[-1]
            yield first + j, rollout[j, :length]


def evaluate_policy(env_or_factory, policy: DiffusionPolicy, backbone: Backbone | None, cfg: EvalConfig,
                    *, execute: int = PolicyConfig.execute, device: str | torch.device | None = "auto",
                    on_rollout=None) -> dict:
    """Success rate over ``cfg.episodes`` episodes with seeds ``cfg.seed + i``.

    ``cfg`` is the run config's ``eval`` section; ``execute`` (actions run per replan) is
    the policy's setting; the policy (and backbone) run on ``device``, the env on the host.

    ``env_or_factory``: an env, or a function building one (needed for ``cfg.num_envs > 1``,
    which runs the episodes ``num_envs`` at a time in a TorchRL ``SerialEnv`` /
    ``ParallelEnv``). Either way episode ``i`` starts from its env seed and draws its
    diffusion noise from a generator seeded with the same number, so the per-episode
    outcomes do not depend on ``num_envs``, on the order of the episodes or on the device.
    Build the envs with a fixed seed (``make_env(..., seed=...)``): robosuite draws parts
    of the scene when it builds the model (Lift's cube size), so envs built without one
    differ by ~1e-4 m from each other whatever the episode seed, and a batched run would
    not meet the serial one's episodes exactly.

    An episode counts as a success when the task's success flag is raised at any step
    (success-once, as robomimic and ManiSkill's own baselines evaluate). For a task with
    stages (:mod:`gap_rl.envs.stages`) the record also says which stages each episode
    reached (``stage_names``, ``episode_stages``: one list of flags per episode, and
    ``stage_counts``), which tells apart policies that both fail.
    ``on_rollout(i, rollout, success)`` sees each episode (e.g. to write a video);
    given one, the rollouts keep their camera images, and every frame is rendered.
    Otherwise, with ``cfg.render_only_read_frames``, a simulator env renders only the
    frames the actor replans from (:class:`~gap_rl.policy.actor.ReplanFrames`); an env
    passed in gets its own setting back afterwards.
    """
    device = resolve_device(device)
    policy.to(device).eval()
    if backbone is not None:
        backbone.to(device)
    actor = policy_actor(policy, backbone, num_inference_steps=cfg.num_inference_steps, execute=execute,
                         seed=cfg.seed, encode_every_step=cfg.encode_every_step)
    frames = actor.frames_read if cfg.render_only_read_frames and on_rollout is None else None
    restore = getattr(env_or_factory, "render_frames", None)
    base_env, owned = _episode_env(env_or_factory, cfg, frames)
    try:
        env = policy_env(base_env, policy, backbone, keep_pixels=on_rollout is not None,
                         encode_every_step=cfg.encode_every_step)
        max_steps = _max_steps(base_env, cfg)
        num_envs = base_env.batch_size.numel()
        episodes = (_batched_episodes if base_env.batch_dims else _serial_episodes)(env, actor, cfg, max_steps)
        stage_names = _stage_names(base_env)
        outcomes, lengths, stages = [None] * cfg.episodes, [None] * cfg.episodes, [None] * cfg.episodes
        t0 = time.perf_counter()
        bar = tqdm(total=cfg.episodes, desc="evaluate", unit="ep", dynamic_ncols=True)
        for i, rollout in episodes:
            success = bool(rollout["next", "success"].any())
            if on_rollout is not None:
                on_rollout(i, rollout, success)
            outcomes[i], lengths[i] = success, rollout.batch_size[0]
            if stage_names:  # the flags stay raised: the last step's are the episode's
                stages[i] = stage_flags(rollout["next"][-1], stage_names).tolist()
            bar.update(1)
            bar.set_postfix(success=f"{sum(o for o in outcomes if o)}/{bar.n}")
        bar.close()
        elapsed = time.perf_counter() - t0
    finally:
        if owned:
            base_env.close()
        else:
            _rendering_only(restore, base_env)
    record = {
        "success_rate": sum(outcomes) / len(outcomes), "successes": sum(outcomes), "episodes": len(outcomes),
        "episode_success": outcomes, "episode_lengths": lengths, "seeds": [cfg.seed + i for i in range(cfg.episodes)],
        "env_steps_per_second": sum(lengths) / elapsed if elapsed > 0 else None,
        "num_envs": num_envs, "render_only_read_frames": frames is not None,
        **device_record(device, getattr(backbone, "autocast", None)),
    }
    if stage_names:
        record.update(stage_names=list(stage_names), episode_stages=stages,
                      stage_counts={n: sum(s[k] for s in stages) for k, n in enumerate(stage_names)})
    return record
