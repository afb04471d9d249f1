"""Glue: clip + predictor -> keypoints -> overlay file and metrics."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch

from gap_rl.keypoint_metrics import keypoint_report
from gap_rl.viz.media import save_frames
from gap_rl.viz.overlay import render_episode
from gap_rl.viz.predictor import KeypointPredictor
from gap_rl.viz.sources import Clip


def _progress(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="frame", leave=False)


def clip_entities(clip: Clip, predictor: KeypointPredictor | None) -> dict[str, list[str]]:
    """Entity names per camera: the adapter's (its keypoint groups) before the clip's.

    Raises when a camera's masks do not match the adapter's entity count.
    """
    out = {}
    for cam in clip.cameras:
        names = predictor.entities_of(cam) if predictor is not None else None
        data_names = clip.entities.get(cam)
        if names is None:
            names = data_names
        if names is None and cam in clip.masks:
            names = [f"entity{i}" for i in range(clip.masks[cam].shape[1])]
        if names is None:
            continue
        if cam in clip.masks and clip.masks[cam].shape[1] != len(names):
            raise ValueError(
                f"{clip.name}: camera {cam!r} has {clip.masks[cam].shape[1]} masks {data_names or ''} but the "
                f"adapter's keypoints are grouped for {len(names)} entities {names}"
            )
        if data_names is not None and list(data_names) != list(names):
            import warnings

            warnings.warn(f"{clip.name}: camera {cam!r}: data entities {data_names} differ in name from the "
                          f"adapter's {names}; groups follow the adapter's order", stacklevel=2)
        out[cam] = list(names)
    return out


def predict_clip(clip: Clip, predictor: KeypointPredictor, *, progress: bool = False) -> dict[str, torch.Tensor]:
    """Keypoints ``[T, K, 2]`` for every camera of the clip the predictor has an adapter for."""
    missing = [cam for cam in clip.cameras if cam not in predictor.adapters]
    if missing:
        raise KeyError(f"{clip.name}: no adapter for camera(s) {missing}; the adapter has {predictor.cameras}")
    bar = _progress(len(clip) * len(clip.cameras), "keypoints", progress)
    try:
        return predictor.predict_cameras(clip.pixels, progress=bar)
    finally:
        if bar is not None:
            bar.close()


def render_clip(
    clip: Clip,
    keypoints: Mapping[str, torch.Tensor] | None,
    out: str | Path,
    *,
    entities: Mapping[str, list[str]] | None = None,
    scale: int = 4,
    mask_style: str = "outline",
    fps: float | None = None,
    title: str = "",
    progress: bool = False,
) -> Path:
    """Write the overlay of a clip: ``.png`` (first frame), ``.mp4`` or ``.gif`` (all)."""
    out = Path(out)
    frames = render_episode(
        clip.pixels, keypoints, masks_by_cam=clip.masks if mask_style != "none" else None,
        entities_by_cam=entities if entities is not None else clip.entities, title=title,
        first_step=clip.first_step, scale=scale, mask_style=mask_style,
    )
    total = 1 if out.suffix.lower() == ".png" else len(clip)
    bar = _progress(total, f"writing {out.name}", progress)
    try:
        save_frames(out, frames, fps or clip.fps, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    return out


def clip_report(clip: Clip, keypoints: Mapping[str, torch.Tensor], entities: Mapping[str, list[str]]) -> dict:
    """:func:`gap_rl.keypoint_metrics.keypoint_report` over the clip's cameras that have masks."""
    cams = [cam for cam in keypoints if cam in clip.masks]
    if not cams:
        raise KeyError(f"{clip.name}: no camera has masks, so there is nothing to score keypoints against")
    return keypoint_report(
        {c: keypoints[c] for c in cams}, {c: clip.masks[c] for c in cams}, {c: entities[c] for c in cams}
    )
