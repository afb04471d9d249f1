"""Frozen-backbone features computed once per stored frame and kept on disk.

The backbone is frozen, so each frame's features never change: they are computed once
(fp16, memory-mapped) and every adapter/policy training step reads them instead of
running the backbone. A cache entry is keyed by the backbone (name, settings, weight
provenance), the image size and preprocessing, and the demo file and selection; any
change gives a new key, hence a new entry. Entries appear atomically (built in a temp
folder, then renamed), so an interrupted build leaves nothing half-written behind.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm.auto import tqdm

from gap_rl.devices import module_device
from gap_rl.filelock import exclusive_lock
from gap_rl.models.backbones import Backbone
from gap_rl.models.backbones.base import images_from_pixels

PREPROCESS_VERSION = 1  # bump when Backbone.preprocess changes
FINGERPRINT_VERSION = 2  # 2: content digest instead of path + mtime


def cache_key(description: dict) -> str:
    blob = json.dumps(description, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def describe(backbone: Backbone, image_size: int, dataset: dict) -> dict:
    """Everything a cached feature depends on (bf16 autocast among the backbone's ``kwargs`` when
    set; the device it was encoded on is not: that is a where, not a what)."""
    prov = backbone.provenance
    return {
        "backbone": getattr(backbone, "variant", type(backbone).__name__),
        "weights": prov.get("sha256") or f"random-init:{prov.get('init_seed')}",
        "kwargs": prov.get("kwargs", {}),
        "input_size": backbone.input_size,
        "image_size": image_size,
        "preprocess": PREPROCESS_VERSION,
        "dataset": dataset,
        "fingerprint": FINGERPRINT_VERSION,
    }


def dataset_fingerprint(path: str | Path, demo_names: Sequence[str]) -> dict:
    """What identifies the frames of ``demo_names`` in a demo file: their names and lengths
    and a digest of their content (actions and the first and last image of each camera).

    Neither the path nor the file's mtime is part of it: the same demos elsewhere, or a
    file reopened without changing these demos, keep their cache entry. Within one process
    the digest is read once per file state (a run asks for it for its feature cache and
    again for its result); any write to the file, which changes its stat, reads it anew.
    """
    fingerprint = _cached_read(path, demo_names)
    return {"demos": list(fingerprint["demos"]), "lengths": list(fingerprint["lengths"]),
            "content_sha256": fingerprint["content_sha256"]}


def content_parts(path: str | Path, demo_names: Sequence[str]) -> dict:
    """The two halves of :func:`dataset_fingerprint`'s digest, kept apart so that demos which
    differ between hosts say why: ``actions_sha256`` (the demonstrator's actions, i.e. the
    physics it acted in) and ``images_sha256`` (the first and last frame of each camera, i.e.
    the renderer). Not part of the feature cache key, which the combined digest already fixes."""
    fingerprint = _cached_read(path, demo_names)
    return {"actions_sha256": fingerprint["actions_sha256"], "images_sha256": fingerprint["images_sha256"]}


def _cached_read(path: str | Path, demo_names: Sequence[str]) -> dict:
    stat = os.stat(path)
    file_state = (stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)
    return _read_fingerprint(str(Path(path).resolve()), file_state, tuple(demo_names))


@functools.lru_cache(maxsize=8)
def _read_fingerprint(path: str, file_state: tuple, demo_names: tuple[str, ...]) -> dict:
    """``file_state`` is only part of the cache key: a changed file is a new entry."""
    import h5py

    digest, actions_digest, images_digest = hashlib.sha256(), hashlib.sha256(), hashlib.sha256()
    lengths = []
    with h5py.File(path, "r") as f:
        for name in demo_names:
            demo = f["data"][name]
            actions = demo["actions"][()]
            lengths.append(int(actions.shape[0]))
            for d in (digest, actions_digest):
                d.update(name.encode() + actions.tobytes())
            for key in sorted(demo["obs"]):
                if key.endswith("_image"):
                    images = demo["obs"][key]
                    for d in (digest, images_digest):
                        d.update(key.encode() + images[0].tobytes() + images[-1].tobytes())
    return {"demos": tuple(demo_names), "lengths": tuple(lengths), "content_sha256": digest.hexdigest(),
            "actions_sha256": actions_digest.hexdigest(), "images_sha256": images_digest.hexdigest()}


def _encode_all(backbone: Backbone, pixels: torch.Tensor, chunk: int, label: str) -> torch.Tensor:
    """fp16 features of ``pixels`` (host), encoded on the backbone's device, kept on the host."""
    device = module_device(backbone)
    out = []
    with torch.no_grad():
        for start in tqdm(range(0, pixels.shape[0], chunk), desc=f"features {label}", unit="chunk", leave=False):
            frames = pixels[start : start + chunk].to(device, non_blocking=True)  # uint8: the smallest copy
            out.append(backbone(images_from_pixels(frames, where=label)).half().cpu())
    return torch.cat(out)


def cached_features(
    episodes: Sequence[TensorDictBase],
    backbone: Backbone,
    cameras: Sequence[str],
    cache_root: str | Path,
    dataset: dict,
    *,
    chunk_size: int = 128,
    drop_pixels: bool = True,
) -> tuple[list[TensorDict], Path]:
    """Episodes with ``(cam, "features")`` fp16 ``[T, C, h, w]`` added (from the cache when present).

    ``dataset`` identifies the frames (see :func:`dataset_fingerprint`); returns the
    episodes and the cache entry's folder.
    """
    if not episodes:
        raise ValueError("no episodes to encode")
    image_size = int(episodes[0].get((cameras[0], "pixels")).shape[-2])
    key = cache_key(describe(backbone, image_size, dataset))
    folder = Path(cache_root) / key
    lengths = [ep.batch_size[0] for ep in episodes]
    if not (folder / "meta.json").is_file():
        Path(cache_root).mkdir(parents=True, exist_ok=True)
        # one process encodes, the others wait for its entry instead of encoding too
        with exclusive_lock(folder, what=f"encoding feature cache {key}"):
            if not (folder / "meta.json").is_file():
                tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=cache_root))
                try:
                    feats = {}
                    for cam in cameras:
                        pixels = torch.cat([ep.get((cam, "pixels")) for ep in episodes])
                        feats[cam] = {"features": _encode_all(backbone, pixels, chunk_size, cam)}
                    TensorDict(feats, batch_size=[sum(lengths)]).memmap(tmp / "features")
                    (tmp / "meta.json").write_text(json.dumps(
                        {"description": describe(backbone, image_size, dataset), "lengths": lengths}, indent=1, default=str))
                    try:
                        os.replace(tmp, folder)
                    except OSError:  # another process built the same entry meanwhile
                        if not (folder / "meta.json").is_file():
                            raise
                finally:
                    shutil.rmtree(tmp, ignore_errors=True)
    meta = json.loads((folder / "meta.json").read_text())
    if meta["lengths"] != lengths:
        raise ValueError(f"feature cache {folder} holds episodes of lengths {meta['lengths'][:5]}..., "
                         f"expected {lengths[:5]}...; delete it to rebuild")
    stored = TensorDict.load_memmap(folder / "features")
    out, start = [], 0
    for ep, length in zip(episodes, lengths):
        ep = ep.exclude(*[(cam, "pixels") for cam in cameras]) if drop_pixels else ep.clone(False)
        for cam in cameras:
            ep.set((cam, "features"), stored[start : start + length][cam, "features"])
        out.append(ep)
        start += length
    return out, folder
