"""Stored demos made ready for training: read, encoded through the feature cache, masks chosen."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from tensordict import TensorDict

from gap_rl.models.backbones import Backbone

CAMERAS = ("agentview", "wrist")


def default_cache_dir() -> Path:
    return Path.home() / ".cache" / "gap_rl" / "features"


def demos_with_features(
    demos_path: str | Path,
    backbone: Backbone,
    cache_root: str | Path,
    *,
    num_demos: int | None = None,
    masks: bool = True,
    cameras: Sequence[str] = CAMERAS,
) -> list[TensorDict]:
    """The first ``num_demos`` demos with ``(cam, "features")`` from the cache (pixels dropped)."""
    from gap_rl.data import list_demos, read_demos
    from gap_rl.data.feature_cache import cached_features, dataset_fingerprint

    episodes = read_demos(demos_path, num_demos=num_demos, with_masks=masks, cameras=list(cameras))
    names = list_demos(demos_path)[: len(episodes)]
    return cached_features(episodes, backbone, cameras, cache_root, dataset_fingerprint(demos_path, names))[0]


def mask_entities(demos_path: str | Path) -> list[str]:
    """Entity names of the file's masks, in mask order."""
    from gap_rl.data import dataset_info

    entities = dataset_info(demos_path)["mask_entities"]
    if not entities:
        raise ValueError(f"{demos_path}: the demos carry no masks (collect them with --masks)")
    return list(next(iter(entities.values())))


def select_entities(episodes, all_entities: list[str], chosen, cameras: Sequence[str] = CAMERAS) -> list[str]:
    """Keep only the masks of the ``chosen`` entities, in that order (all when empty)."""
    if not chosen:
        return list(all_entities)
    unknown = [name for name in chosen if name not in all_entities]
    if unknown:
        raise ValueError(f"entities {unknown} are not among the masks' entities {all_entities}")
    index = [all_entities.index(name) for name in chosen]
    for ep in episodes:
        for cam in cameras:
            ep.set((cam, "masks"), ep.get((cam, "masks"))[:, index])
    return list(chosen)
