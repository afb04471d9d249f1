"""Numbers that say whether keypoint groups sit on their entities or have collapsed.

Everything follows the GAP conventions (docs/conventions.md): keypoints ``[N, K, 2]`` in
the pixel-centre [-1, 1] plane, masks ``[N, M, H, W]`` bool, and keypoint group ``m`` is
the ``m``-th contiguous block of ``K // M`` keypoints, supervised by mask ``m``. A
sample whose mask ``m`` is empty (entity out of view) does not count for entity ``m`` in
any mask-based metric.

Per-entity functions return ``[M]`` tensors (NaN where no sample qualifies);
:func:`keypoint_report` gathers all of them into plain, JSON-safe floats (``None``
instead of NaN).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch

from gap_rl.geometry import mask_moments, to_pixels
from gap_rl.objectives.gap import GAP_TERMS, gap_terms

#: GAPLoss defaults, used for the collapse threshold and the target spread.
DELTA_MIN = 0.15
SPREAD_SCALE = 0.8


def _split_groups(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    k = keypoints.shape[-2]
    if num_groups < 1 or k % num_groups:
        raise ValueError(f"{k} keypoints cannot be split into {num_groups} equal groups")
    return keypoints.reshape(*keypoints.shape[:-2], num_groups, k // num_groups, 2)


def _check_pair(keypoints: torch.Tensor, masks: torch.Tensor) -> None:
    if keypoints.dim() != 3 or keypoints.shape[-1] != 2:
        raise ValueError(f"keypoints must be [N, K, 2], got {tuple(keypoints.shape)}")
    if masks.dim() != 4 or masks.dtype != torch.bool:
        raise ValueError(f"masks must be bool [N, M, H, W], got {masks.dtype} {tuple(masks.shape)}")
    if masks.shape[0] != keypoints.shape[0]:
        raise ValueError(
            f"keypoints ({keypoints.shape[0]} samples) and masks ({masks.shape[0]} samples) differ in length"
        )
    _split_groups(keypoints, masks.shape[1])


def _masked_mean(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over dim 0 of ``values [N, M]`` where ``valid [N, M]``; NaN where none is valid."""
    valid = valid.to(values.dtype)
    count = valid.sum(0)
    total = torch.where(valid.bool(), values, torch.zeros_like(values)).sum(0)
    return torch.where(count > 0, total / count.clamp_min(1), torch.full_like(total, float("nan")))


def on_mask_fraction(keypoints: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """Per entity, the share of its group's keypoints whose pixel lies on its mask.

    ``keypoints [N, K, 2]``, ``masks [N, M, H, W]`` bool -> ``[M]``; samples whose mask m
    is empty do not count for entity m (NaN if it is empty everywhere). A keypoint's
    pixel is the one whose centre is nearest (:func:`gap_rl.geometry.to_pixels`, rounded).
    """
    _check_pair(keypoints, masks)
    n, m, height, width = masks.shape
    groups = _split_groups(keypoints, m)  # [N, M, G, 2]
    px = to_pixels(groups, height, width).round().long()
    col = px[..., 0].clamp(0, width - 1)
    row = px[..., 1].clamp(0, height - 1)
    sample = torch.arange(n, device=masks.device)[:, None, None]
    entity = torch.arange(m, device=masks.device)[None, :, None]
    hits = masks[sample, entity, row, col].float()  # [N, M, G]
    valid = masks.flatten(-2).any(-1)  # [N, M]
    return _masked_mean(hits.mean(-1), valid)


def nearest_neighbour_distances(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    """Distance from each keypoint to its nearest group-mate, ``[N, M, G]``.

    Raises for groups of one keypoint, which have no neighbour.
    """
    groups = _split_groups(keypoints, num_groups)
    g = groups.shape[-2]
    if g < 2:
        raise ValueError("groups of one keypoint have no pairwise distance")
    dist = torch.cdist(groups, groups)
    dist = dist.masked_fill(torch.eye(g, dtype=torch.bool, device=dist.device), float("inf"))
    return dist.amin(-1)


def min_pairwise_distance(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    """Mean over samples and keypoints of the distance to the nearest group-mate, ``[M]``.

    Counts every sample (keypoints exist whether or not their entity is in view).
    """
    return nearest_neighbour_distances(keypoints, num_groups).mean(dim=(0, -1))


def collapse_fraction(keypoints: torch.Tensor, num_groups: int, delta_min: float = DELTA_MIN) -> torch.Tensor:
    """Per group, the share of samples whose mean nearest-neighbour distance is below ``delta_min``.

    For sample n and group m let ``d(n, m) = mean_k min_{j != k} ||p_k - p_j||`` over the
    group's keypoints; the result is ``mean_n [d(n, m) < delta_min]``, ``[M]``. 1.0 means
    the group has collapsed in every sample. Counts every sample.
    """
    per_sample = nearest_neighbour_distances(keypoints, num_groups).mean(-1)  # [N, M]
    return (per_sample < delta_min).float().mean(0)


def group_spread(keypoints: torch.Tensor, num_groups: int) -> torch.Tensor:
    """``sigma_p = mean_k ||p_k - p_bar||`` for every (sample, group), ``[N, M]``."""
    groups = _split_groups(keypoints, num_groups)
    return (groups - groups.mean(-2, keepdim=True)).norm(dim=-1).mean(-1)


def target_spread(masks: torch.Tensor, spread_scale: float = SPREAD_SCALE) -> tuple[torch.Tensor, torch.Tensor]:
    """GAPLoss's ``sigma_target = spread_scale * sqrt(A / pi)`` ``[N, M]`` and validity ``[N, M]``.

    ``A`` is the mask area in image-plane units (the whole image is 4).
    """
    _, area, valid = mask_moments(masks)
    return spread_scale * (area / math.pi).sqrt(), valid


def mask_sizes(masks: torch.Tensor, spread_scale: float = SPREAD_SCALE) -> dict[str, torch.Tensor]:
    """How large each entity appears, in the units of ``delta_min``: ``[M]`` tensors.

    ``visible_fraction``; over the samples where the entity is visible, the median
    ``pixels`` of its mask, the median ``equivalent_radius`` ``sqrt(A / pi)`` (image-plane
    units, the image is 2 wide) and the median ``spread_target`` GAPLoss asks of its group.
    An entity whose diameter ``2 * equivalent_radius`` is below ``delta_min`` cannot hold
    even two of its keypoints at that spacing. NaN where the entity is never visible.
    """
    if masks.dim() != 4 or masks.dtype != torch.bool:
        raise ValueError(f"masks must be bool [N, M, H, W], got {masks.dtype} {tuple(masks.shape)}")
    radius, valid = target_spread(masks, spread_scale=1.0)
    pixels = masks.flatten(-2).sum(-1).float()

    def visible_median(values: torch.Tensor) -> torch.Tensor:
        return torch.stack([values[valid[:, i], i].median() if valid[:, i].any() else values.new_tensor(float("nan"))
                            for i in range(values.shape[1])])

    return {"visible_fraction": valid.float().mean(0), "pixels": visible_median(pixels),
            "equivalent_radius": visible_median(radius), "spread_target": spread_scale * visible_median(radius)}


def spread_ratio(keypoints: torch.Tensor, masks: torch.Tensor, spread_scale: float = SPREAD_SCALE) -> torch.Tensor:
    """Per entity, the mean over visible samples of ``sigma_p / sigma_target``, ``[M]``.

    1.0 is what GAPLoss asks for; well below 1 the group is bunched up, above 1 it spills
    beyond the entity. NaN where the entity is never visible.
    """
    _check_pair(keypoints, masks)
    sigma_p = group_spread(keypoints, masks.shape[1])
    sigma_t, valid = target_spread(masks, spread_scale)
    return _masked_mean(sigma_p / sigma_t.clamp_min(1e-12), valid)


def temporal_jitter(
    keypoints: torch.Tensor,
    masks: torch.Tensor,
    episodes_index: torch.Tensor | Sequence[int] | None = None,
) -> dict[str, torch.Tensor]:
    """How much keypoints move between consecutive frames, against their entity's motion.

    Samples are frames in time order; ``episodes_index [N]`` gives each one's episode
    (``None``: all one episode). A *pair* is two consecutive samples ``(t, t+1)`` of the
    same episode in which entity m is visible in both. For such a pair, with ``p_k`` the
    group's keypoints and ``c`` the mask centroid (:func:`gap_rl.geometry.mask_moments`),
    ``dp_k = p_k(t+1) - p_k(t)`` and ``dc = c(t+1) - c(t)``:

    * ``kp_motion = mean over pairs and k of ||dp_k||``: raw keypoint displacement;
    * ``centroid_motion = mean over pairs of ||dc||``: the entity's own motion;
    * ``motion_ratio = kp_motion / centroid_motion`` (ratio of the two means; NaN when
      the entity never moves): about 1 for keypoints that follow the entity, far above
      1 for keypoints that flicker while it moves little;
    * ``jitter = mean over pairs and k of ||dp_k - dc||``: the displacement the entity's
      translation does not explain; 0 for keypoints rigidly carried by a translating
      entity (rotation and deformation also count here).

    Distances are in image-plane units (the image is 2 wide). Each value is ``[M]``;
    ``num_pairs [M]`` counts the pairs. Entities with no pair get NaN.
    """
    _check_pair(keypoints, masks)
    n, m = masks.shape[:2]
    if episodes_index is None:
        episodes = torch.zeros(n, dtype=torch.long)
    else:
        episodes = torch.as_tensor(episodes_index).reshape(-1)
        if episodes.numel() != n:
            raise ValueError(f"episodes_index has {episodes.numel()} entries for {n} samples")
    nan = torch.full((m,), float("nan"))
    empty = {"kp_motion": nan, "centroid_motion": nan, "motion_ratio": nan, "jitter": nan,
             "num_pairs": torch.zeros(m)}
    if n < 2:
        return empty
    groups = _split_groups(keypoints.float(), m)  # [N, M, G, 2]
    centroid, _, valid = mask_moments(masks)  # [N, M, 2], [N, M]
    same = (episodes[1:] == episodes[:-1]).to(valid.device)  # [N-1]
    pair = valid[1:] & valid[:-1] & same[:, None]  # [N-1, M]
    dp = groups[1:] - groups[:-1]  # [N-1, M, G, 2]
    dc = centroid[1:] - centroid[:-1]  # [N-1, M, 2]
    kp_motion = _masked_mean(dp.norm(dim=-1).mean(-1), pair)
    centroid_motion = _masked_mean(dc.norm(dim=-1), pair)
    jitter = _masked_mean((dp - dc.unsqueeze(-2)).norm(dim=-1).mean(-1), pair)
    ratio = torch.where(centroid_motion > 0, kp_motion / centroid_motion.clamp_min(1e-12),
                        torch.full_like(kp_motion, float("nan")))
    return {"kp_motion": kp_motion, "centroid_motion": centroid_motion, "motion_ratio": ratio,
            "jitter": jitter, "num_pairs": pair.sum(0).float()}


def _plain(value) -> float | None:
    value = float(value)
    return None if math.isnan(value) or math.isinf(value) else value


def _mean_of(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


def camera_report(
    keypoints: torch.Tensor,
    masks: torch.Tensor,
    entities: Sequence[str] | None = None,
    episodes_index: torch.Tensor | Sequence[int] | None = None,
    *,
    delta_min: float = DELTA_MIN,
    spread_scale: float = SPREAD_SCALE,
) -> dict:
    """:func:`keypoint_report` for one camera (see there for the fields)."""
    keypoints = torch.as_tensor(keypoints).detach().float().cpu()
    masks = torch.as_tensor(masks).detach().cpu()
    _check_pair(keypoints, masks)
    n, m = masks.shape[:2]
    k = keypoints.shape[1]
    names = list(entities) if entities is not None else [f"entity{i}" for i in range(m)]
    if len(names) != m:
        raise ValueError(f"{len(names)} entity names {names} for {m} mask channels")
    if len(set(names)) != m:
        raise ValueError(f"entity names must be distinct, got {names}")

    centroid, _, valid = mask_moments(masks)
    sigma_t, _ = target_spread(masks, spread_scale)
    sigma_p = group_spread(keypoints, m)
    groups = _split_groups(keypoints, m)
    center_error = (groups.mean(-2) - centroid).norm(dim=-1)
    terms, _ = gap_terms(keypoints, masks, delta_min=delta_min, spread_scale=spread_scale)
    per_entity: dict[str, torch.Tensor] = {
        "visible_fraction": valid.float().mean(0),
        "on_mask": on_mask_fraction(keypoints, masks),
        "spread_ratio": spread_ratio(keypoints, masks, spread_scale),
        "sigma_p": _masked_mean(sigma_p, valid),
        "sigma_target": _masked_mean(sigma_t, valid),
        "center_error": _masked_mean(center_error, valid),
        **{f"gap_{name}": _masked_mean(terms[name], valid) for name in GAP_TERMS},
    }
    if k // m >= 2:
        per_entity["min_pairwise_distance"] = min_pairwise_distance(keypoints, m)
        per_entity["collapse_fraction"] = collapse_fraction(keypoints, m, delta_min)
    else:
        per_entity["min_pairwise_distance"] = torch.full((m,), float("nan"))
        per_entity["collapse_fraction"] = torch.full((m,), float("nan"))
    per_entity.update(temporal_jitter(keypoints, masks, episodes_index))

    out_entities = {}
    for i, name in enumerate(names):
        row = {metric: _plain(values[i]) for metric, values in per_entity.items()}
        row["num_visible"] = int(valid[:, i].sum())
        row["num_pairs"] = int(per_entity["num_pairs"][i])
        out_entities[name] = row
    metrics = [key for key in per_entity if key != "num_pairs"]
    return {
        "num_samples": int(n),
        "num_keypoints": int(k),
        "keypoints_per_entity": int(k // m),
        "entities": out_entities,
        "mean": {metric: _mean_of([out_entities[e][metric] for e in names]) for metric in metrics},
    }


def keypoint_report(
    keypoints_by_cam: Mapping[str, torch.Tensor],
    masks_by_cam: Mapping[str, torch.Tensor],
    entities_by_cam: Mapping[str, Sequence[str]] | None = None,
    episodes_index: torch.Tensor | Sequence[int] | None = None,
    *,
    delta_min: float = DELTA_MIN,
    spread_scale: float = SPREAD_SCALE,
) -> dict:
    """All keypoint metrics per camera and entity, as plain JSON-serialisable values.

    Args:
        keypoints_by_cam: camera -> keypoints ``[N, K, 2]`` (frames of held-out episodes,
            concatenated in time order).
        masks_by_cam: camera -> masks ``[N, M, H, W]`` bool for the same frames.
        entities_by_cam: camera -> the M entity names (mask order); default
            ``entity0..``.
        episodes_index: ``[N]`` episode id of every frame, for the temporal metrics
            (``None``: one episode).

    Returns ``{"config": {...}, "cameras": {cam: {"num_samples", "num_keypoints",
    "keypoints_per_entity", "entities": {name: {...}}, "mean": {...}}}}`` where each
    entity holds ``visible_fraction``, ``on_mask`` (:func:`on_mask_fraction`),
    ``spread_ratio``, ``sigma_p``, ``sigma_target`` (:func:`spread_ratio`),
    ``center_error`` (mean ``||p_bar - c||``), ``gap_center`` / ``gap_spread`` /
    ``gap_div`` / ``gap_cover`` (the unweighted GAPLoss terms,
    :func:`gap_rl.objectives.gap.gap_terms`; ``cover`` whether or not it was optimised),
    ``min_pairwise_distance``, ``collapse_fraction`` (below ``delta_min``),
    ``kp_motion`` / ``centroid_motion`` / ``motion_ratio`` / ``jitter``
    (:func:`temporal_jitter`), ``num_visible`` and ``num_pairs``. Mask-based values
    average over the samples where the entity is visible; collapse values over all
    samples. A value with nothing to average over is ``None`` (never NaN); ``mean``
    averages each metric over the entities that have it.
    """
    missing = [cam for cam in keypoints_by_cam if cam not in masks_by_cam]
    if missing:
        raise KeyError(f"keypoint_report: no masks for cameras {missing}; masks given for {sorted(masks_by_cam)}")
    entities_by_cam = entities_by_cam or {}
    cameras = {
        cam: camera_report(
            keypoints, masks_by_cam[cam], entities_by_cam.get(cam), episodes_index,
            delta_min=delta_min, spread_scale=spread_scale,
        )
        for cam, keypoints in keypoints_by_cam.items()
    }
    return {"config": {"delta_min": delta_min, "spread_scale": spread_scale}, "cameras": cameras}
