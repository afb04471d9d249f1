"""Reading and writing images and videos (PNG, MP4 through imageio-ffmpeg, GIF)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")
_MACRO_BLOCK = 16  # H.264 works on 16 x 16 blocks; pad rather than let ffmpeg resample


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write one uint8 RGB image ``[H, W, 3]`` as PNG (parent folders created)."""
    import imageio.v2 as imageio

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: single frames are written as .png")
    _check_image(image, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, image)
    return path


def _check_image(image: np.ndarray, path) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        shape = getattr(image, "shape", None)
        raise ValueError(f"{path}: frames must be uint8 numpy [H, W, 3], got {getattr(image, 'dtype', type(image))} {shape}")


def _pad_to(image: np.ndarray, height: int, width: int) -> np.ndarray:
    return np.pad(image, ((0, height - image.shape[0]), (0, width - image.shape[1]), (0, 0)))


def save_video(
    path: str | Path,
    frames: Iterable[np.ndarray],
    fps: float = 10.0,
    *,
    progress=None,
) -> int:
    """Write uint8 RGB frames to ``path`` (``.mp4``: H.264 via imageio-ffmpeg; ``.gif``).

    Frames may be a generator (they are encoded as they come). MP4 frames are padded
    (black, bottom/right) to a multiple of 16 px so ffmpeg does not resample them;
    every frame is padded to the first one's padded size. ``progress``: an optional
    tqdm-like object whose ``update(1)`` is called per frame. Returns the frame count.
    """
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{path}: videos are written as {' or '.join(VIDEO_SUFFIXES)}, not {suffix or 'no suffix'}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        writer = imageio.get_writer(
            path, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=8,
            pixelformat="yuv420p", macro_block_size=1,
        )
    else:
        writer = imageio.get_writer(path, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
    count, size = 0, None
    try:
        for frame in frames:
            _check_image(frame, path)
            if size is None:
                h, w = frame.shape[:2]
                if suffix == ".mp4":
                    h, w = -(-h // _MACRO_BLOCK) * _MACRO_BLOCK, -(-w // _MACRO_BLOCK) * _MACRO_BLOCK
                size = (h, w)
            if frame.shape[0] > size[0] or frame.shape[1] > size[1]:
                raise ValueError(f"{path}: frame {count} is {frame.shape[:2]}, larger than the first frame's {size}")
            writer.append_data(_pad_to(frame, *size))
            count += 1
            if progress is not None:
                progress.update(1)
    finally:
        writer.close()
    if count == 0:
        path.unlink(missing_ok=True)
        raise ValueError(f"{path}: no frames to write")
    return count


def save_frames(path: str | Path, frames: Iterable[np.ndarray], fps: float = 10.0, *, progress=None) -> int:
    """``.png``: the first frame only; ``.mp4`` / ``.gif``: all of them. Returns frames written."""
    if Path(path).suffix.lower() == ".png":
        first = next(iter(frames), None)
        if first is None:
            raise ValueError(f"{path}: no frame to write")
        save_png(path, first)
        if progress is not None:
            progress.update(1)
        return 1
    return save_video(path, frames, fps, progress=progress)


def count_frames(path: str | Path) -> int:
    """Number of frames in a video file (decodes it; meant for tests and checks)."""
    import imageio.v2 as imageio

    with imageio.get_reader(path) as reader:
        return sum(1 for _ in reader)


def square_crop(frame: np.ndarray) -> np.ndarray:
    """The centred square of side ``min(H, W)``."""
    h, w = frame.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    return frame[top: top + side, left: left + side]


def read_video(
    path: str | Path,
    *,
    start: int = 0,
    max_frames: int | None = None,
    stride: int = 1,
    size: int | None = 224,
    crop: str = "center",
) -> tuple[np.ndarray, float]:
    """Frames of any video imageio can read, as uint8 RGB ``[T, S, S, 3]``, and its fps.

    Keeps frames ``start, start + stride, ...`` (at most ``max_frames``), centre-crops
    them to a square (``crop="center"``; ``"none"`` keeps the aspect ratio, which the
    backbone's square resize then distorts) and resizes to ``size`` px (``None``: as is;
    with ``crop="none"`` the longer side becomes ``size``).
    """
    import imageio.v2 as imageio

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such video file")
    if crop not in ("center", "none"):
        raise ValueError(f"crop must be 'center' or 'none', got {crop!r}")
    if stride < 1 or start < 0:
        raise ValueError(f"need stride >= 1 and start >= 0, got stride={stride}, start={start}")
    try:
        reader = imageio.get_reader(path)
    except Exception as err:
        raise ValueError(f"{path}: imageio cannot open this as a video ({type(err).__name__}: {err})") from err
    frames = []
    with reader:
        fps = float(reader.get_meta_data().get("fps", 10.0) or 10.0)
        for i, frame in enumerate(reader):
            if i < start or (i - start) % stride:
                continue
            frame = np.asarray(frame)
            if frame.ndim == 2:
                frame = np.repeat(frame[..., None], 3, axis=-1)
            frame = frame[..., :3].astype(np.uint8, copy=False)
            if crop == "center":
                frame = square_crop(frame)
            if size is not None:
                h, w = frame.shape[:2]
                factor = size / max(h, w)
                new = (max(1, round(w * factor)), max(1, round(h * factor)))
                interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
                frame = cv2.resize(frame, new, interpolation=interp)
            frames.append(np.ascontiguousarray(frame))
            if max_frames is not None and len(frames) >= max_frames:
                break
    if not frames:
        raise ValueError(f"{path}: no frames read (start={start}, stride={stride}, max_frames={max_frames})")
    return np.stack(frames), fps / stride
