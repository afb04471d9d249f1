"""The GAP objective (paper §III-C) as a TorchRL loss module."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from gap_rl.geometry import mask_moments, pixel_centres
from gap_rl.objectives.gap_defaults import (DEFAULT_DELTA_MIN, DEFAULT_SPREAD_SCALE, DEFAULT_WEIGHTS, GAP_TERMS,
                                           PAPER_TERMS)


# Distances are sqrt(sum of squares + _EPS): finite gradients when two keypoints coincide.
_EPS = 1e-12
_COVER_CHUNK = 2**24  # keypoint-pixel distances held at once by the cover term


def _distance(diff: torch.Tensor) -> torch.Tensor:
    return (diff.pow(2).sum(-1) + _EPS).sqrt()


def _cover(groups: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """Two-sided squared chamfer distance between each keypoint group and its mask's pixels.

    ``groups [N, M, G, 2]``, ``masks [N, M, H, W]`` -> ``[N, M]``: the mean over keypoints
    of the squared distance to the nearest mask pixel (keypoints on the object) plus the
    mean over mask pixels of the squared distance to the nearest keypoint (the object's
    whole shape covered, its protrusions too). The centroid and one radius that the
    paper's terms match are the same for an object and its rotated copy; this term is not.
    Empty masks give 0.

    Only mask pixels are compared (each mask's pixel centres gathered, padded to the
    largest mask of the chunk), and samples go through in chunks of about
    ``_COVER_CHUNK`` distances: objects are small, and a metrics pass covers thousands of frames.
    """
    height, width = masks.shape[-2:]
    ys = pixel_centres(height, device=masks.device, dtype=groups.dtype)
    xs = pixel_centres(width, device=masks.device, dtype=groups.dtype)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(-1, 2)  # [HW, 2] (x, y)
    on = masks.flatten(-2)  # [N, M, HW]
    count = on.sum(-1)  # [N, M]
    # beyond any squared distance in [-1, 1]^2 (at most 8): padding never wins a min
    far = torch.full((), 10.0, dtype=groups.dtype, device=groups.device)
    largest = max(1, int(count.max())) if count.numel() else 1
    step = max(1, _COVER_CHUNK // max(1, groups[0, ..., 0].numel() * largest))
    out = []
    for start in range(0, groups.shape[0], step):
        g, c, o = groups[start:start + step], count[start:start + step], on[start:start + step]
        size = max(1, int(c.max()))
        first = torch.argsort((~o).to(torch.uint8), dim=-1, stable=True)[..., :size]  # mask pixels first
        points = grid[first]  # [n, M, P, 2]
        real = torch.arange(size, device=masks.device) < c.unsqueeze(-1)  # [n, M, P]
        d2 = (g.unsqueeze(-2) - points.unsqueeze(-3)).pow(2).sum(-1)  # [n, M, G, P]
        to_mask = torch.where(real.unsqueeze(-2), d2, far).amin(dim=-1).mean(dim=-1)
        to_keypoint = (d2.amin(dim=-2) * real).sum(-1) / c.clamp_min(1)
        out.append(torch.where(c > 0, to_mask + to_keypoint, torch.zeros_like(to_mask)))
    return torch.cat(out) if out else groups.new_zeros(groups.shape[:2])


def gap_terms(
    keypoints: torch.Tensor,
    masks: torch.Tensor,
    *,
    delta_min: float,
    spread_scale: float,
    with_cover: bool = True,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Unweighted GAP terms per (sample, entity).

    ``keypoints [N, K, 2]``, ``masks [N, M, H, W]`` bool. Keypoint group m (the m-th
    contiguous block of K // M) belongs to mask m. Returns the terms of :data:`GAP_TERMS`
    (``cover`` only ``with_cover``: it costs a distance per keypoint and pixel, more than
    the other three together), each ``[N, M]``, and ``valid [N, M]`` (mask non-empty).
    Invalid pairs hold zeros.
    """
    n, k, _ = keypoints.shape
    m = masks.shape[1]
    groups = keypoints.reshape(n, m, k // m, 2)
    centroid, area, valid = mask_moments(masks)

    mean = groups.mean(dim=2)
    center = (mean - centroid).pow(2).sum(-1)

    sigma_p = _distance(groups - mean.unsqueeze(2)).mean(dim=2)
    sigma_target = spread_scale * (area / torch.pi).sqrt()
    spread = (sigma_p - sigma_target).pow(2)

    per_group = groups.shape[2]
    if per_group > 1:
        pairwise = _distance(groups.unsqueeze(3) - groups.unsqueeze(2))
        eye = torch.eye(per_group, dtype=torch.bool, device=keypoints.device)
        nearest = pairwise.masked_fill(eye, float("inf")).amin(dim=-1)
        div = (delta_min - nearest).clamp_min(0).pow(2).mean(dim=-1)
    else:  # a single keypoint has no neighbour to keep away from
        div = torch.zeros_like(center)

    values = {"center": center, "spread": spread, "div": div}
    if with_cover:
        values["cover"] = _cover(groups, masks)
    terms = {name: torch.where(valid, value, torch.zeros_like(value)) for name, value in values.items()}
    return terms, valid


class GAPLoss(LossModule):
    """Geometric Anchor Pre-training loss: keypoint groups pulled onto entity masks.

    For each camera the K keypoints are split into M contiguous groups, group m
    supervised by mask m: its mean is pulled onto the mask centroid (``center``), its
    mean distance to that mean is matched to ``spread_scale * sqrt(area / pi)``
    (``spread``), and keypoints closer than ``delta_min`` to their nearest group-mate
    are pushed apart (``div``). The optional ``cover`` term (not the paper's; see
    :func:`_cover`) pulls the group onto the mask's pixels and over its whole shape;
    it is computed, and reported, only when ``terms`` holds it.
    Coordinates and areas use the pixel-centre [-1, 1]
    convention of :mod:`gap_rl.geometry`. Entities with an empty mask in a sample are
    skipped; each term is the mean over the valid (camera, sample, entity) triples and
    is zero when there are none.

    Args:
        adapter_network: optional module run on the input first (e.g. a
            TensorDictModule writing keypoints from features), so the loss owns the
            parameters a trainer optimises. Without it the keypoints must be present.
        cameras: camera names; keys are then ``(cam, keypoints)`` / ``(cam, masks)``.
            ``None`` reads the keys at the root.
        terms: which terms contribute a ``loss_*`` entry (default the paper's three;
            fewer for the loss ablation); the paper's other terms are still reported,
            detached, as diagnostics.

    Returns a TensorDict with ``loss_<term>`` (weighted) for each enabled term and
    the unweighted ``<term>`` values plus ``num_valid`` as diagnostics.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read from the input (prefixed by the camera name when cameras are given).

        Attributes:
            keypoints: ``[..., K, 2]`` keypoints in [-1, 1]. Defaults to ``"keypoints"``.
            masks: ``[..., M, H, W]`` bool entity masks. Defaults to ``"masks"``.
        """

        keypoints: NestedKey = "keypoints"
        masks: NestedKey = "masks"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        adapter_network: TensorDictModuleBase | None = None,
        *,
        cameras: Sequence[str] | None = None,
        lambda_center: float = DEFAULT_WEIGHTS["center"],
        lambda_spread: float = DEFAULT_WEIGHTS["spread"],
        lambda_div: float = DEFAULT_WEIGHTS["div"],
        lambda_cover: float = DEFAULT_WEIGHTS["cover"],
        delta_min: float = DEFAULT_DELTA_MIN,
        spread_scale: float = DEFAULT_SPREAD_SCALE,
        terms: Iterable[str] = PAPER_TERMS,
    ):
        super().__init__()
        terms = tuple(terms)
        unknown = set(terms) - set(GAP_TERMS)
        if unknown:
            raise ValueError(f"unknown GAP terms {sorted(unknown)}; expected a subset of {GAP_TERMS}")
        if delta_min < 0 or spread_scale <= 0:
            raise ValueError(f"need delta_min >= 0 and spread_scale > 0, got {delta_min}, {spread_scale}")
        self.adapter_network = adapter_network
        self.cameras = tuple(cameras) if cameras is not None else None
        self.weights = {"center": lambda_center, "spread": lambda_spread, "div": lambda_div, "cover": lambda_cover}
        self.delta_min = delta_min
        self.spread_scale = spread_scale
        self.terms = terms

    def _prefixed(self, key: NestedKey, camera: str | None) -> NestedKey:
        if camera is None:
            return key
        return (camera, *((key,) if isinstance(key, str) else key))

    def key_pairs(self) -> list[tuple[NestedKey, NestedKey]]:
        """(keypoints key, masks key) for every camera."""
        cams = self.cameras if self.cameras is not None else (None,)
        return [
            (self._prefixed(self.tensor_keys.keypoints, c), self._prefixed(self.tensor_keys.masks, c))
            for c in cams
        ]

    @property
    def in_keys(self) -> list[NestedKey]:
        return [key for pair in self.key_pairs() for key in pair]

    def _read_pair(self, td: TensorDictBase, kp_key: NestedKey, mask_key: NestedKey):
        for key in (kp_key, mask_key):
            if key not in td.keys(include_nested=True):
                raise KeyError(f"GAPLoss: input has no entry {key!r}; it has {sorted(map(str, td.keys(True, True)))}")
        keypoints, masks = td.get(kp_key), td.get(mask_key)
        if keypoints.dim() < 2 or keypoints.shape[-1] != 2:
            raise ValueError(f"GAPLoss: {kp_key!r} must be [..., K, 2], got {tuple(keypoints.shape)}")
        if masks.dtype != torch.bool:
            raise TypeError(f"GAPLoss: {mask_key!r} must be bool, got {masks.dtype}")
        if masks.dim() != keypoints.dim() + 1 or masks.shape[:-3] != keypoints.shape[:-2]:
            raise ValueError(
                f"GAPLoss: {mask_key!r} of shape {tuple(masks.shape)} does not match {kp_key!r} of "
                f"shape {tuple(keypoints.shape)}; expected masks [..., M, H, W] with the same leading dims"
            )
        k, m = keypoints.shape[-2], masks.shape[-3]
        if m == 0 or k % m != 0:
            raise ValueError(
                f"GAPLoss: {k} keypoints in {kp_key!r} cannot be split into {m} equal groups for the "
                f"{m} masks of {mask_key!r} (K % M must be 0)"
            )
        return keypoints.reshape(-1, k, 2), masks.reshape(-1, *masks.shape[-3:])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.adapter_network is not None:
            tensordict = self.adapter_network(tensordict)
        sums = None
        num_valid = None
        for kp_key, mask_key in self.key_pairs():
            keypoints, masks = self._read_pair(tensordict, kp_key, mask_key)
            terms, valid = gap_terms(
                keypoints, masks, delta_min=self.delta_min, spread_scale=self.spread_scale,
                with_cover="cover" in self.terms,
            )
            cam_sums = {name: value.sum() for name, value in terms.items()}
            cam_valid = valid.sum()
            if sums is None:
                sums, num_valid = cam_sums, cam_valid
            else:
                sums = {name: sums[name] + cam_sums[name] for name in sums}
                num_valid = num_valid + cam_valid
        denominator = num_valid.clamp_min(1).to(sums["center"].dtype)
        out = {}
        for name in sums:
            mean = sums[name] / denominator
            if name in self.terms:
                out[f"loss_{name}"] = self.weights[name] * mean
            out[name] = mean.detach()
        out["num_valid"] = num_valid.detach()
        return TensorDict(out, batch_size=[])
