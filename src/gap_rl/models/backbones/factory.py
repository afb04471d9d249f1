"""Backbones built from a config dict, with random initialisation made repeatable.

A random-init backbone's weights come from the RNG; seeding its construction makes
the same config give the same network in every process, which the feature cache
relies on (its key includes the init seed) and which the provenance records.
"""

from __future__ import annotations

import torch

from gap_rl.devices import check_autocast, on_host
from gap_rl.models.backbones import Backbone, backbone_class, build_backbone, check_backbone_kwargs


def backbone_settings(name: str, weights, init_seed: int = 0, kwargs: dict | None = None,
                      autocast: str | None = None) -> dict:
    """The settings dict :func:`backbone_from_config` reads. ``autocast`` joins it only when
    set, so full-precision backbones keep the cache keys they always had."""
    check_backbone_kwargs(name, kwargs or {})
    return {"name": name, "weights": weights, "init_seed": init_seed, **(kwargs or {}),
            **({"autocast": autocast} if autocast else {})}


def trainable_settings(cfg: dict) -> dict:
    """``cfg`` as end-to-end training builds it: not frozen, and with GroupNorm in place of
    BatchNorm where the network has BatchNorm (Diffusion Policy's encoders; a ViT has none)."""
    norm = {"norm": "group"} if backbone_class(cfg["name"]).has_batchnorm else {}
    return {**cfg, "frozen": False, **norm}


def backbone_from_config(cfg: dict, device: torch.device | str | None = None) -> Backbone:
    """``{"name": ..., "weights": None | "pretrained" | path, "init_seed": 0, "autocast": None | "bf16",
    **kwargs}``, built on the host (the same random init on every device), then moved to ``device``.

    ``autocast`` (absent or None: full precision) is recorded among the settings
    (``provenance["kwargs"]``) only when set, so the cache keys of full-precision
    backbones are the ones they always had.
    """
    cfg = dict(cfg)
    name = cfg.pop("name")
    weights = cfg.pop("weights", None)
    init_seed = int(cfg.pop("init_seed", 0))
    autocast = check_autocast(cfg.pop("autocast", None))
    with torch.random.fork_rng(devices=[]), on_host():
        torch.manual_seed(init_seed)
        backbone = build_backbone(name, weights=weights, **cfg)
    if not backbone.provenance.get("pretrained"):
        backbone.provenance["init_seed"] = init_seed
    backbone.autocast = autocast
    backbone.provenance["kwargs"] = {**cfg, **({"autocast": autocast} if autocast else {})}
    return backbone if device is None else backbone.to(device)


def backbone_from_meta(meta: dict, weights=None, **overrides) -> Backbone:
    """Rebuild the backbone a :func:`backbone_meta` record describes (random init exactly,
    through its init seed); ``weights`` and ``overrides`` replace the recorded choices."""
    cfg = {"name": meta["name"], "weights": weights, "init_seed": meta.get("init_seed", 0),
           **dict(meta.get("kwargs") or {}), **overrides}
    return backbone_from_config(cfg)


def backbone_meta(cfg: dict, backbone: Backbone) -> dict:
    """What an adapter checkpoint records to rebuild its backbone (random init included)."""
    kwargs = {k: v for k, v in cfg.items() if k not in ("name", "weights", "init_seed")}
    return {"name": cfg["name"], "kwargs": kwargs, "init_seed": int(cfg.get("init_seed", 0)),
            "provenance": backbone.provenance}
