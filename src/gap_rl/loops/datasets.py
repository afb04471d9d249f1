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


def training_demos_record(demos_path: str | Path, num_demos: int) -> dict:
    """Which demos a run trains on, for its result: the file, how many, their frames and the
    content digest of :func:`~gap_rl.data.feature_cache.dataset_fingerprint` (actions, first and
    last image per camera). Two runs with the same digest saw the same demos, wherever and on
    whichever host their files were collected; a different digest says their data differed, and
    its two parts (:func:`~gap_rl.data.feature_cache.content_parts`) whether in the actions, the
    frames or both."""
    from gap_rl.data import list_demos
    from gap_rl.data.feature_cache import content_parts, dataset_fingerprint

    names = list_demos(demos_path)
    if len(names) < num_demos:
        raise ValueError(f"{demos_path}: holds {len(names)} demos, the run trains on {num_demos}")
    fingerprint = dataset_fingerprint(demos_path, names[:num_demos])
    return {"file": Path(demos_path).name, **file_origin(demos_path), "num_demos": num_demos, "first": names[0],
            "last": names[num_demos - 1], "frames": sum(fingerprint["lengths"]),
            "content_sha256": fingerprint["content_sha256"], **content_parts(demos_path, names[:num_demos])}


def file_origin(demos_path: str | Path) -> dict:
    """The task a demo file was collected on and its kind of episodes, as the file records
    them (``env_args["gap_rl"]``): ``{"task": name or None, "episodes": "demos" | "resets"}``.
    Files from before scene collection say no kind; theirs are the expert's demos."""
    from gap_rl.data import dataset_info

    ours = (dataset_info(demos_path)["env_args"] or {}).get("gap_rl") or {}
    return {"task": ours.get("task"), "episodes": ours.get("frames", "demos")}


def features_as_float(batch: TensorDict, cameras: Sequence[str] = CAMERAS) -> TensorDict:
    """Cached features are stored fp16; training runs in fp32 (cast on the batch's device)."""
    for cam in cameras:
        batch.set((cam, "features"), batch.get((cam, "features")).float())
    return batch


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


def require_actions(demos_path: str | Path) -> None:
    """Refuse a file whose actions are not a demonstrator's: scenes collected with
    ``--frames resets`` (:mod:`gap_rl.envs.experts.scenes`) only hold the robot still."""
    frames = file_origin(demos_path)["episodes"]
    if frames != "demos":
        raise ValueError(f"{demos_path}: its episodes are {frames!r} frames without an expert's actions "
                         f"(env_args gap_rl.frames); a policy needs demos. Use it for GAP pre-training only.")


def policy_inputs(method: str, backbone_cfg: dict, demos_path, cache_root, *, num_demos: int,
                  masks: bool = False, cameras: Sequence[str] = CAMERAS, device=None):
    """The target demos as a method trains on them, and the backbones involved.

    Frozen-backbone methods get cached features (and the masks, with ``masks=True``);
    methods whose backbone trains (``e2e``) get raw frames and one trainable backbone per camera. Returns ``(episodes, channels, frozen, e2e_backbones, bb_cfg)``
    where ``frozen`` is the frozen backbone (None for e2e) and ``bb_cfg`` the config the
    backbones were built from. The frozen backbone encodes on ``device`` (default: the
    host); trainable ones stay on the host until training moves the policy.
    """
    from gap_rl.data import read_demos
    from gap_rl.methods import get_method
    from gap_rl.models.backbones.factory import backbone_from_config, trainable_settings

    require_actions(demos_path)
    if get_method(method).trains_backbone:
        bb_cfg = trainable_settings(backbone_cfg)
        backbones = {cam: backbone_from_config(bb_cfg) for cam in cameras}
        episodes = read_demos(demos_path, num_demos=num_demos, cameras=list(cameras))
        return episodes, backbones[cameras[0]].out_channels, None, backbones, bb_cfg
    frozen = backbone_from_config(backbone_cfg, device=device)
    episodes = demos_with_features(demos_path, frozen, cache_root, num_demos=num_demos, masks=masks, cameras=cameras)
    return episodes, episodes[0].get((cameras[0], "features")).shape[-3], frozen, None, dict(backbone_cfg)
