"""GAP pretraining of per-camera keypoint adapters on a proxy dataset with masks."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import torch
from tensordict import TensorDictBase

from gap_rl.config import AdapterConfig, ProxyConfig
from gap_rl.data import make_frame_buffer
from gap_rl.devices import module_device, on_host, resolve_device
from gap_rl.keypoint_metrics import min_pairwise_distance, on_mask_fraction
from gap_rl.loops.datasets import CAMERAS, features_as_float
from gap_rl.loops.fit import FitConfig, fit
from gap_rl.models.adapters import KeypointAdapter
from gap_rl.models.adapters.io import save_adapters
from gap_rl.objectives import GAPLoss
from gap_rl.transforms.keypoints import adapter_modules

# ProxyConfig fields that say which file the episodes come from (see pretrain_gap's data)
PROXY_FILE_FIELDS = ("task", "frames", "num_demos")


@torch.no_grad()
def keypoint_quality(adapters: dict, episodes: Sequence[TensorDictBase], cameras, entities) -> dict:
    """On-mask fraction and spacing per camera and entity, on the given frames (the adapters
    run on their device; the scores are computed on the host)."""
    report = {}
    for cam in cameras:
        device = module_device(adapters[cam])
        feats = torch.cat([ep.get((cam, "features")) for ep in episodes]).to(device).float()
        masks = torch.cat([ep.get((cam, "masks")) for ep in episodes])
        kp = adapters[cam](feats).cpu()
        on = on_mask_fraction(kp, masks).tolist()
        spacing = min_pairwise_distance(kp, masks.shape[1]).tolist()
        report[cam] = {name: {"on_mask": on[i], "min_pairwise": spacing[i]} for i, name in enumerate(entities)}
    return report


def pretrain_gap(
    episodes: Sequence[TensorDictBase],
    entities: Sequence[str],
    out_dir: str | Path,
    proxy: ProxyConfig,
    adapter: AdapterConfig,
    *,
    backbone_meta: dict,
    cameras: Sequence[str] = CAMERAS,
    holdout_episodes: int = 1,
    min_holdout_frames: int = 32,
    checkpoint_every: int = 500,
    logger=None,
    stop_after: int | None = None,
    device: torch.device | str | None = None,
    data: dict | None = None,
) -> dict:
    """Train adapters with GAPLoss on episodes carrying ``(cam, "features")`` and ``(cam, "masks")``.

    ``proxy`` (steps, batch size, lr, the loss's terms and weights, seed) and ``adapter``
    (keypoints, width, temperature) are the run config's sections, whose defaults are the
    grid's; their fields naming the proxy file (task, frames, num_demos) are not recorded,
    since the episodes may come from anywhere: ``data`` records the file instead
    (:func:`~gap_rl.loops.datasets.training_demos_record`). The last ``holdout_episodes``
    episodes are held out for the keypoint-quality report, and more before them while they
    hold fewer than ``min_holdout_frames`` frames and are fewer than half the episodes (a
    file of one-frame reset scenes would otherwise be scored on one frame). Saves the
    adapters (see :mod:`gap_rl.models.adapters.io`) in ``out_dir/adapter`` and returns a
    summary with the report before and after training. The adapters are
    built on the host (the same init on every device) and train on ``device``
    (default ``"auto"``).
    """
    device = resolve_device(device)
    cameras = list(cameras)
    if len(episodes) <= holdout_episodes:
        raise ValueError(f"need more than {holdout_episodes} proxy episodes, got {len(episodes)}")
    while (holdout_episodes < len(episodes) // 2
           and sum(len(ep) for ep in episodes[-holdout_episodes:]) < min_holdout_frames):
        holdout_episodes += 1
    train_eps, held_out = episodes[: -holdout_episodes or None], episodes[-holdout_episodes:]
    channels = train_eps[0].get((cameras[0], "features")).shape[-3]
    kwargs = dict(in_channels=channels, num_keypoints=adapter.num_keypoints, hidden_channels=adapter.hidden_channels,
                  learnable_temperature=adapter.learnable_temperature)
    torch.manual_seed(proxy.seed)
    with on_host():
        adapters = {cam: KeypointAdapter(**kwargs) for cam in cameras}
        loss = GAPLoss(
            adapter_modules(adapters), cameras=cameras, lambda_center=proxy.lambda_center,
            lambda_spread=proxy.lambda_spread, lambda_div=proxy.lambda_div, lambda_cover=proxy.lambda_cover,
            delta_min=proxy.delta_min,
            spread_scale=proxy.spread_scale, terms=tuple(proxy.terms),
        )
    loss.to(device)
    before = keypoint_quality(adapters, held_out, cameras, entities)
    keys = [(cam, k) for cam in cameras for k in ("features", "masks")]
    buffer = make_frame_buffer(train_eps, keys=keys, batch_size=proxy.batch_size, seed=proxy.seed, device=device)
    fit_cfg = FitConfig(steps=proxy.steps, lr=proxy.lr, checkpoint_every=checkpoint_every, seed=proxy.seed,
                        log_every=min(50, proxy.steps))
    result = fit(loss, buffer, fit_cfg, Path(out_dir) / "train", logger=logger, desc="gap",
                 prepare=lambda b: features_as_float(b, cameras), stop_after=stop_after, device=device)
    trained_on = {k: v for k, v in asdict(proxy).items() if k not in PROXY_FILE_FIELDS}
    summary = {"config": {"proxy": trained_on, "adapter": asdict(adapter), "cameras": cameras,
                          "holdout_episodes": holdout_episodes},
               **({"data": data} if data is not None else {}),
               "fit": {k: v for k, v in result.items() if k != "ema"}}
    if not result["finished"]:
        return summary
    after = keypoint_quality(adapters, held_out, cameras, entities)
    summary.update({"keypoints_before": before, "keypoints_after": after})
    save_adapters(Path(out_dir) / "adapter", adapters, {
        "kind": "keypoint", "kwargs": kwargs, "entities": {cam: list(entities) for cam in cameras},
        "backbone": backbone_meta, "pretraining": summary,
    })
    return summary
