"""Policy rollouts in the simulator: the pipeline a user would compose by hand."""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv
from tqdm.auto import tqdm

from gap_rl.models.backbones import Backbone
from gap_rl.policy import DiffusionPolicy
from gap_rl.policy.actor import DiffusionChunkActor, RecedingHorizonActor, receding_horizon_actor
from gap_rl.transforms import KeypointEncoder, VFMEncoder
from gap_rl.transforms.keypoints import KEYPOINTS, cat_cameras
from gap_rl.transforms.history import frame_history


@dataclass
class EvalConfig:
    episodes: int = 20
    seed: int = 100_000
    image_size: int = 84
    max_episode_steps: int | None = None
    num_inference_steps: int = 10
    execute: int = 8
    #: run the backbone in the env on every frame (the plain transform composition)
    #: rather than in the actor when it replans; both give the same actions
    encode_every_step: bool = False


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


def evaluate_policy(base_env, policy: DiffusionPolicy, backbone: Backbone | None, cfg: EvalConfig,
                    *, on_rollout=None) -> dict:
    """Success rate over ``cfg.episodes`` episodes with seeds ``cfg.seed + i``.

    An episode counts as a success when the task's success flag is raised at any step
    (success-once, as robomimic and ManiSkill's own baselines evaluate).
    ``on_rollout(i, rollout, success)`` sees each episode (e.g. to write a video);
    given one, the rollouts keep their camera images.
    """
    env = policy_env(base_env, policy, backbone, keep_pixels=on_rollout is not None,
                     encode_every_step=cfg.encode_every_step)
    policy.eval()
    actor = policy_actor(policy, backbone, num_inference_steps=cfg.num_inference_steps, execute=cfg.execute,
                         seed=cfg.seed, encode_every_step=cfg.encode_every_step)
    max_steps = cfg.max_episode_steps or getattr(base_env, "max_episode_steps", 400)
    outcomes, lengths = [], []
    t0 = time.perf_counter()
    bar = tqdm(range(cfg.episodes), desc="evaluate", unit="ep", dynamic_ncols=True)
    for i in bar:
        env.set_seed(cfg.seed + i)
        with torch.no_grad():
            rollout = env.rollout(max_steps, actor, break_when_any_done=True)
        success = bool(rollout["next", "success"].any())
        if on_rollout is not None:
            on_rollout(i, rollout, success)
        outcomes.append(success)
        lengths.append(rollout.batch_size[0])
        bar.set_postfix(success=f"{sum(outcomes)}/{len(outcomes)}")
    elapsed = time.perf_counter() - t0
    return {
        "success_rate": sum(outcomes) / len(outcomes), "successes": sum(outcomes), "episodes": len(outcomes),
        "episode_success": outcomes, "episode_lengths": lengths, "seeds": [cfg.seed + i for i in range(cfg.episodes)],
        "env_steps_per_second": sum(lengths) / elapsed if elapsed > 0 else None,
    }
