"""Frames -> keypoints through a frozen backbone and per-camera keypoint adapters."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from gap_rl.models.adapters import KeypointAdapter
from gap_rl.models.adapters.io import load_adapters
from gap_rl.models.backbones import Backbone, build_backbone
from gap_rl.models.backbones.factory import backbone_from_meta
from gap_rl.models.backbones.base import images_from_pixels

RANDOM_ADAPTER_NOTE = (
    "RANDOM ADAPTER: the keypoint adapter is randomly initialised, not GAP-pretrained; "
    "the keypoints shown are meaningless and only exercise the pipeline"
)


def weights_from_meta(backbone_meta: Mapping) -> str | None:
    """The ``weights`` argument that rebuilds the backbone a checkpoint recorded.

    Provenance ``pretrained: false`` -> ``None`` (random init, warned loudly); an official
    checkpoint (provenance has a ``url``) -> ``"pretrained"``; otherwise the recorded file.
    """
    prov = dict(backbone_meta.get("provenance") or {})
    if not prov.get("pretrained", False):
        return None
    if prov.get("url"):
        return "pretrained"
    source = prov.get("source")
    if source and Path(source).is_file():
        return str(source)
    raise FileNotFoundError(
        f"the checkpoint's backbone weights were read from {source!r}, which does not exist here; "
        "pass weights= (CLI: --weights PATH|pretrained|none)"
    )


def _as_frames(frames) -> torch.Tensor:
    if isinstance(frames, np.ndarray):
        frames = torch.from_numpy(np.ascontiguousarray(frames))
    if not isinstance(frames, torch.Tensor) or frames.dtype != torch.uint8 or frames.dim() != 4 or frames.shape[-1] != 3:
        raise ValueError(
            f"frames must be uint8 [T, H, W, 3], got {getattr(frames, 'dtype', type(frames))} "
            f"{tuple(getattr(frames, 'shape', ()))}"
        )
    return frames


class KeypointPredictor:
    """Map uint8 frames ``[T, H, W, 3]`` of a camera to keypoints ``[T, K, 2]``.

    Runs ``backbone`` then the camera's :class:`KeypointAdapter` in chunks of
    ``chunk_size`` frames under ``torch.inference_mode``. ``entities`` (camera -> names)
    sets the keypoint groups for display and metrics.

    Build it with :meth:`from_checkpoint` (an adapter folder written by
    :func:`gap_rl.models.adapters.io.save_adapters`) or :meth:`random` (a random adapter,
    for smoke tests and figures that say so: ``is_random`` is then True).
    """

    def __init__(
        self,
        backbone: Backbone,
        adapters: Mapping[str, torch.nn.Module],
        entities: Mapping[str, Sequence[str]] | None = None,
        *,
        device: str | torch.device = "cpu",
        chunk_size: int = 32,
        meta: Mapping | None = None,
        is_random: bool = False,
    ):
        if not adapters:
            raise ValueError("KeypointPredictor needs at least one camera adapter")
        for cam, module in adapters.items():
            if not isinstance(module, KeypointAdapter):
                raise TypeError(f"camera {cam!r}: adapter is {type(module).__name__}, not a KeypointAdapter")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.device = torch.device(device)
        self.backbone = backbone.to(self.device).eval()
        self.adapters = {cam: m.to(self.device).eval() for cam, m in adapters.items()}
        self.entities = {cam: list(v) for cam, v in (entities or {}).items()}
        self.chunk_size = chunk_size
        self.meta = dict(meta or {})
        self.is_random = is_random
        for cam, names in self.entities.items():
            if cam in self.adapters and self.adapters[cam].num_keypoints % max(len(names), 1):
                raise ValueError(
                    f"camera {cam!r}: {self.adapters[cam].num_keypoints} keypoints cannot be split "
                    f"into groups for the {len(names)} entities {names}"
                )

    @property
    def cameras(self) -> list[str]:
        return list(self.adapters)

    def num_keypoints(self, camera: str) -> int:
        return self.adapters[self._adapter(camera)[0]].num_keypoints

    def entities_of(self, camera: str) -> list[str] | None:
        return self.entities.get(camera)

    def _adapter(self, camera: str) -> tuple[str, torch.nn.Module]:
        if camera not in self.adapters:
            raise KeyError(f"no adapter for camera {camera!r}; this checkpoint has {self.cameras}")
        return camera, self.adapters[camera]

    @classmethod
    def from_checkpoint(
        cls,
        folder: str | Path,
        *,
        weights: str | Path | None = "meta",
        device: str | torch.device = "cpu",
        chunk_size: int = 32,
    ) -> "KeypointPredictor":
        """Rebuild backbone and adapters from an adapter checkpoint folder.

        ``weights``: ``"meta"`` (default), the backbone weights the checkpoint's meta records
        (:func:`weights_from_meta`); else ``None`` / ``"pretrained"`` / a path, as for
        :func:`gap_rl.models.backbones.build_backbone`.
        """
        folder = Path(folder)
        adapters, meta = load_adapters(folder)
        if meta.get("kind") != "keypoint":
            raise ValueError(f"{folder}: adapter kind is {meta.get('kind')!r}; only 'keypoint' adapters give keypoints")
        backbone_meta = meta.get("backbone")
        if not backbone_meta or "name" not in backbone_meta:
            raise KeyError(f"{folder}/adapter.json has no 'backbone': {{'name': ...}} entry to rebuild the backbone from")
        if isinstance(weights, str) and weights == "meta":
            weights = weights_from_meta(backbone_meta)
        # the recorded init seed rebuilds a randomly initialised backbone exactly
        backbone = backbone_from_meta(backbone_meta, weights)
        expected = adapters[next(iter(adapters))].in_channels
        if backbone.out_channels != expected:
            raise ValueError(
                f"{folder}: backbone {backbone_meta['name']} with {backbone_meta.get('kwargs')} gives "
                f"{backbone.out_channels} channels, the adapters expect {expected}"
            )
        return cls(backbone, adapters, meta.get("entities"), device=device, chunk_size=chunk_size, meta=meta)

    @classmethod
    def random(
        cls,
        cameras: Sequence[str],
        entities: Mapping[str, Sequence[str]],
        *,
        keypoints_per_entity: int = 4,
        backbone: str = "resnet18",
        backbone_kwargs: Mapping | None = None,
        weights: str | Path | None = None,
        hidden_channels: int = 64,
        temperature: float = 0.05,
        seed: int = 0,
        device: str | torch.device = "cpu",
        chunk_size: int = 32,
    ) -> "KeypointPredictor":
        """Randomly initialised adapters (and, with ``weights=None``, backbone), warned loudly.

        A low softmax ``temperature`` spreads the random keypoints over the image instead
        of piling them at its centre, which makes overlays of the pipeline readable.
        """
        warnings.warn(RANDOM_ADAPTER_NOTE, stacklevel=2)
        kwargs = dict(backbone_kwargs or {})
        net = build_backbone(backbone, weights=weights, **kwargs)
        generator_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        try:
            adapters = {}
            for cam in cameras:
                if cam not in entities:
                    raise KeyError(f"random adapter: no entity names for camera {cam!r}")
                adapters[cam] = KeypointAdapter(
                    net.out_channels, num_keypoints=keypoints_per_entity * len(entities[cam]),
                    hidden_channels=hidden_channels, temperature=temperature,
                )
        finally:
            torch.random.set_rng_state(generator_state)
        meta = {"kind": "keypoint", "random": True,
                "backbone": {"name": backbone, "kwargs": kwargs, "provenance": net.provenance}}
        return cls(net, adapters, {c: entities[c] for c in cameras}, device=device,
                   chunk_size=chunk_size, meta=meta, is_random=True)

    def predict(self, frames, camera: str, *, progress=None) -> torch.Tensor:
        """uint8 frames ``[T, H, W, 3]`` (numpy or torch) -> keypoints ``[T, K, 2]`` (CPU float)."""
        _, adapter = self._adapter(camera)
        frames = _as_frames(frames)
        outputs = []
        with torch.inference_mode():
            for chunk in frames.split(self.chunk_size):
                images = images_from_pixels(chunk.to(self.device), where=camera)
                outputs.append(adapter(self.backbone(images)).float().cpu())
                if progress is not None:
                    progress.update(len(chunk))
        if not outputs:
            return torch.zeros(0, adapter.num_keypoints, 2)
        return torch.cat(outputs)

    def predict_cameras(self, pixels_by_cam: Mapping[str, object], *, progress=None) -> dict[str, torch.Tensor]:
        """``{cam: frames [T, H, W, 3]}`` -> ``{cam: keypoints [T, K, 2]}`` for every given camera."""
        return {cam: self.predict(frames, cam, progress=progress) for cam, frames in pixels_by_cam.items()}

    __call__ = predict
