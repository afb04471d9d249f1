"""Keypoints and entity masks drawn on camera frames.

Frames are uint8 RGB ``[H, W, 3]``; keypoints ``[K, 2]`` in the pixel-centre [-1, 1]
convention of :mod:`gap_rl.geometry`; masks ``[M, H, W]`` bool. Keypoint ``k`` belongs
to group ``k // (K // M)`` and is drawn in ``PALETTE[group]``; mask ``m`` is outlined
and/or tinted in the same colour, so a group sitting on its entity reads at a glance.

Drawing happens on a copy upscaled by an integer ``scale`` (nearest neighbour, so each
source pixel becomes a ``scale x scale`` block). A keypoint at continuous source pixel
``u`` (:func:`gap_rl.geometry.to_pixels`; pixel 0's centre is 0.0) lands at
``(u + 0.5) * scale - 0.5`` in the upscaled image: the centre of the same block.
Markers are drawn with OpenCV's sub-pixel ``shift``, so they are centred exactly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np
import torch

from gap_rl.geometry import to_pixels

# Okabe-Ito colour-blind-safe colours first, then a few distinct extras (RGB).
PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 159, 0),    # orange
    (86, 180, 233),   # sky blue
    (0, 158, 115),    # bluish green
    (240, 228, 66),   # yellow
    (204, 121, 167),  # reddish purple
    (213, 94, 0),     # vermillion
    (0, 114, 178),    # blue
    (255, 255, 255),  # white
    (150, 90, 40),    # brown
    (120, 220, 120),  # light green
)
MASK_STYLES = ("outline", "tint", "both", "none")
_OUTLINE = (0, 0, 0)
_BACKGROUND = (24, 24, 24)
_TEXT = (235, 235, 235)
_SHIFT = 4  # OpenCV sub-pixel bits: coordinates in 1/16 px
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def group_colour(group: int, palette: Sequence[tuple[int, int, int]] = PALETTE) -> tuple[int, int, int]:
    """Colour of entity group ``group`` (the palette wraps around)."""
    return tuple(int(c) for c in palette[group % len(palette)])


def keypoint_groups(num_keypoints: int, num_groups: int) -> np.ndarray:
    """Group of each keypoint, ``k // (K // M)``, as an int array ``[K]``."""
    if num_groups < 1 or num_keypoints % num_groups:
        raise ValueError(f"{num_keypoints} keypoints cannot be split into {num_groups} equal groups")
    return np.arange(num_keypoints) // (num_keypoints // num_groups)


def keypoints_to_canvas(keypoints, height: int, width: int, scale: int) -> np.ndarray:
    """[-1, 1] keypoints ``[K, 2]`` -> continuous (x, y) in the upscaled image ``[K, 2]``."""
    points = torch.as_tensor(np.asarray(keypoints, dtype=np.float32))
    src = to_pixels(points, height, width).numpy()
    return (src + 0.5) * scale - 0.5


def _as_uint8_frame(frame) -> np.ndarray:
    frame = frame.detach().cpu().numpy() if isinstance(frame, torch.Tensor) else np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 [H, W, 3], got {frame.dtype} {list(frame.shape)}")
    return frame


def upscale(frame: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour integer upscaling ``[H, W, C] -> [H*s, W*s, C]``."""
    if scale < 1 or int(scale) != scale:
        raise ValueError(f"scale must be a positive integer, got {scale}")
    scale = int(scale)
    return np.ascontiguousarray(frame.repeat(scale, axis=0).repeat(scale, axis=1))


def _draw_masks(canvas: np.ndarray, masks: np.ndarray, scale: int, style: str, palette, alpha: float) -> None:
    if style == "none":
        return
    for m, mask in enumerate(masks):
        if not mask.any():
            continue
        big = upscale(mask[..., None].astype(np.uint8), scale)[..., 0]
        colour = np.array(group_colour(m, palette), dtype=np.float32)
        if style in ("tint", "both"):
            region = big.astype(bool)
            canvas[region] = (canvas[region] * (1 - alpha) + colour * alpha).round().astype(np.uint8)
        if style in ("outline", "both"):
            contours, _ = cv2.findContours(big, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(canvas, contours, -1, tuple(int(c) for c in colour), max(1, scale // 3))


def draw_camera(
    frame,
    keypoints=None,
    *,
    num_groups: int = 1,
    masks=None,
    scale: int = 4,
    mask_style: str = "outline",
    tint_alpha: float = 0.35,
    radius: float | None = None,
    palette: Sequence[tuple[int, int, int]] = PALETTE,
) -> np.ndarray:
    """One camera's frame, upscaled, with masks and keypoints drawn on it.

    Args:
        frame: uint8 ``[H, W, 3]``.
        keypoints: ``[K, 2]`` in [-1, 1] or ``None``.
        num_groups: M; keypoint k is coloured by ``k // (K // M)``. When masks are given
            it must equal their count.
        masks: optional bool ``[M, H, W]``, drawn per ``mask_style`` (one of
            :data:`MASK_STYLES`).
        scale: integer upscaling factor (4 turns 84 px into 336 px).
        radius: marker radius in output pixels (default ``max(3, 0.9 * scale)``).

    Returns uint8 ``[H*scale, W*scale, 3]``. Each marker is a filled disc of the group
    colour with a black rim; the disc covers the keypoint's own (upscaled) pixel.
    """
    frame = _as_uint8_frame(frame)
    if mask_style not in MASK_STYLES:
        raise ValueError(f"mask_style must be one of {MASK_STYLES}, got {mask_style!r}")
    height, width = frame.shape[:2]
    canvas = upscale(frame, scale)
    if masks is not None:
        masks = masks.detach().cpu().numpy() if isinstance(masks, torch.Tensor) else np.asarray(masks)
        if masks.ndim != 3 or masks.shape[1:] != (height, width):
            raise ValueError(f"masks must be [M, {height}, {width}], got {list(masks.shape)}")
        if masks.shape[0] != num_groups:
            raise ValueError(f"{masks.shape[0]} masks given but num_groups={num_groups}")
        _draw_masks(canvas, masks.astype(bool), scale, mask_style, palette, tint_alpha)
    if keypoints is not None:
        kp = keypoints.detach().cpu().numpy() if isinstance(keypoints, torch.Tensor) else np.asarray(keypoints)
        if kp.ndim != 2 or kp.shape[-1] != 2:
            raise ValueError(f"keypoints must be [K, 2], got {list(kp.shape)}")
        groups = keypoint_groups(kp.shape[0], num_groups)
        points = keypoints_to_canvas(kp, height, width, scale)
        r = radius if radius is not None else max(3.0, 0.9 * scale)
        one = 1 << _SHIFT
        for (x, y), g in zip(points, groups):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            centre = (int(round(x * one)), int(round(y * one)))
            cv2.circle(canvas, centre, int(round((r + 1) * one)), _OUTLINE, -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(canvas, centre, int(round(r * one)), group_colour(int(g), palette), -1, cv2.LINE_AA, _SHIFT)
    return canvas


def _text_size(text: str, font_scale: float) -> tuple[int, int]:
    (w, h), base = cv2.getTextSize(text, _FONT, font_scale, 1)
    return w, h + base


def label_panel(
    width: int,
    title: str,
    entities: Sequence[str] | None = None,
    *,
    font_scale: float = 0.4,
    palette: Sequence[tuple[int, int, int]] = PALETTE,
) -> np.ndarray:
    """A dark strip ``[h, width, 3]``: the title, then a colour swatch per entity (wrapping)."""
    pad, line_h = 4, _text_size("Ag", font_scale)[1] + 4
    swatch = line_h - 6
    lines: list[list[tuple[int, str]]] = [[]]
    x = pad
    for m, name in enumerate(entities or ()):
        item_w = swatch + 3 + _text_size(name, font_scale)[0] + 8
        if lines[-1] and x + item_w > width - pad:
            lines.append([])
            x = pad
        lines[-1].append((m, name))
        x += item_w
    if not lines[-1]:
        lines.pop()
    height = pad + line_h * (1 + len(lines)) + pad
    panel = np.full((height, width, 3), _BACKGROUND, dtype=np.uint8)
    baseline = pad + line_h - 5
    cv2.putText(panel, title, (pad, baseline), _FONT, font_scale, _TEXT, 1, cv2.LINE_AA)
    for row, items in enumerate(lines, start=1):
        x, top = pad, pad + row * line_h + 2
        for m, name in items:
            cv2.rectangle(panel, (x, top), (x + swatch, top + swatch), group_colour(m, palette), -1)
            cv2.putText(panel, name, (x + swatch + 3, top + swatch), _FONT, font_scale, _TEXT, 1, cv2.LINE_AA)
            x += swatch + 3 + _text_size(name, font_scale)[0] + 8
    return panel


def _stack_rows(images: Sequence[np.ndarray]) -> np.ndarray:
    width = max(img.shape[1] for img in images)
    rows = [np.pad(img, ((0, 0), (0, width - img.shape[1]), (0, 0))) for img in images]
    return np.concatenate(rows, axis=0)


def side_by_side(columns: Sequence[np.ndarray], gap: int = 4) -> np.ndarray:
    """Place images left to right on the dark background, top-aligned, ``gap`` px apart."""
    height = max(img.shape[0] for img in columns)
    width = sum(img.shape[1] for img in columns) + gap * (len(columns) - 1)
    out = np.full((height, width, 3), _BACKGROUND, dtype=np.uint8)
    x = 0
    for img in columns:
        out[: img.shape[0], x: x + img.shape[1]] = img
        x += img.shape[1] + gap
    return out


def render_frame(
    pixels_by_cam: Mapping[str, object],
    keypoints_by_cam: Mapping[str, object] | None = None,
    *,
    masks_by_cam: Mapping[str, object] | None = None,
    entities_by_cam: Mapping[str, Sequence[str]] | None = None,
    title: str = "",
    scale: int = 4,
    mask_style: str = "outline",
    palette: Sequence[tuple[int, int, int]] = PALETTE,
) -> np.ndarray:
    """All cameras of one time step side by side, each with a label strip under it.

    ``pixels_by_cam``: camera -> uint8 ``[H, W, 3]``; ``keypoints_by_cam``: camera ->
    ``[K, 2]``; ``masks_by_cam``: camera -> bool ``[M, H, W]``; ``entities_by_cam``:
    camera -> the M entity names, which fix the group count and the legend. Without
    names the group count comes from the masks, else 1. ``title`` is prefixed to each
    camera's label (e.g. ``"t=12"``).
    """
    keypoints_by_cam = keypoints_by_cam or {}
    masks_by_cam = masks_by_cam or {}
    entities_by_cam = entities_by_cam or {}
    columns = []
    for cam, frame in pixels_by_cam.items():
        masks = masks_by_cam.get(cam)
        names = entities_by_cam.get(cam)
        if names is not None:
            num_groups = len(names)
        elif masks is not None:
            num_groups = int(masks.shape[0])
        else:
            num_groups = 1
        if masks is not None and int(masks.shape[0]) != num_groups:
            raise ValueError(
                f"camera {cam!r}: {int(masks.shape[0])} masks but {num_groups} entity names {list(names)}"
            )
        image = draw_camera(
            frame, keypoints_by_cam.get(cam), num_groups=num_groups, masks=masks, scale=scale,
            mask_style=mask_style, palette=palette,
        )
        label = f"{title}  {cam}" if title else cam
        columns.append(_stack_rows([image, label_panel(image.shape[1], label, names, palette=palette)]))
    if not columns:
        raise ValueError("render_frame: no camera frames given")
    return side_by_side(columns)


def render_episode(
    pixels_by_cam: Mapping[str, object],
    keypoints_by_cam: Mapping[str, object] | None = None,
    *,
    masks_by_cam: Mapping[str, object] | None = None,
    entities_by_cam: Mapping[str, Sequence[str]] | None = None,
    title: str = "",
    first_step: int = 0,
    **kwargs,
):
    """Yield one :func:`render_frame` image per time step.

    Inputs as in :func:`render_frame` with a leading time dim ``T`` (pixels
    ``[T, H, W, 3]``, keypoints ``[T, K, 2]``, masks ``[T, M, H, W]``); every camera
    must have the same T. Labels read ``"<title> t=<step>"``.
    """
    keypoints_by_cam = keypoints_by_cam or {}
    masks_by_cam = masks_by_cam or {}
    lengths = {cam: len(p) for cam, p in pixels_by_cam.items()}
    for name, source in (("keypoints", keypoints_by_cam), ("masks", masks_by_cam)):
        lengths.update({f"{cam} {name}": len(v) for cam, v in source.items()})
    if len(set(lengths.values())) > 1:
        raise ValueError(f"render_episode: cameras disagree on the number of steps: {lengths}")
    steps = next(iter(lengths.values()), 0)
    for t in range(steps):
        label = f"{title} t={first_step + t}".strip()
        yield render_frame(
            {cam: p[t] for cam, p in pixels_by_cam.items()},
            {cam: k[t] for cam, k in keypoints_by_cam.items()},
            masks_by_cam={cam: m[t] for cam, m in masks_by_cam.items()},
            entities_by_cam=entities_by_cam,
            title=label,
            **kwargs,
        )
