from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from gap_rl.devices import module_device
from gap_rl.models.backbones import Backbone
from gap_rl.models.backbones.base import images_from_pixels


class VFMEncoder(Transform):
    """Frozen backbone features for several cameras: ``(cam, "pixels") -> (cam, "features")``.

    Accepts uint8 images ``[..., H, W, 3]`` as envs emit them, or float ``[..., 3, H, W]``
    in [0, 1] (after ``ToTensorImage``). The backbone runs in eval mode without
    gradients, in chunks of ``chunk_size`` images so a replay-buffer batch of any size
    fits in memory. The backbone runs on its own device; features come back on the
    images' device. The observation spec gains ``[..., C, h, w]`` float entries.

    Args:
        backbone: one backbone shared by all cameras, or a mapping camera -> backbone
            (the paper gives each camera its own instance).
        cameras: camera names.
        in_key / out_key: the leaf keys under each camera.
        keep_pixels: keep the images next to the features (off: they are dropped from
            outputs and spec, which is what training on features wants).
    """

    def __init__(
        self,
        backbone: Backbone | Mapping[str, Backbone],
        cameras: Sequence[str],
        *,
        in_key: str = "pixels",
        out_key: str = "features",
        keep_pixels: bool = True,
        chunk_size: int = 256,
    ):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("VFMEncoder needs at least one camera")
        super().__init__(
            in_keys=[(cam, in_key) for cam in cameras],
            out_keys=[(cam, out_key) for cam in cameras],
        )
        if isinstance(backbone, Mapping):
            missing = [cam for cam in cameras if cam not in backbone]
            if missing:
                raise KeyError(f"VFMEncoder: no backbone given for cameras {missing}")
            self.backbones = torch.nn.ModuleDict({cam: backbone[cam] for cam in cameras})
        else:
            self.backbones = torch.nn.ModuleDict({cam: backbone for cam in cameras})
        for net in self.backbones.values():
            net.freeze()
        self.cameras = cameras
        self.keep_pixels = keep_pixels
        self.chunk_size = chunk_size

    @staticmethod
    def _as_float_chw(images: torch.Tensor, key) -> torch.Tensor:
        return images_from_pixels(images, where=key)

    def encode(self, camera: str, images: torch.Tensor) -> torch.Tensor:
        """Features of ``camera``'s images (uint8 HWC or float CHW, any leading dims)."""
        return self._features(camera, self._as_float_chw(images, (camera, self.in_keys[0][1])))

    def _features(self, camera: str, images: torch.Tensor) -> torch.Tensor:
        net = self.backbones[camera]
        lead = images.shape[:-3]
        flat = images.reshape(-1, *images.shape[-3:])
        with torch.no_grad():
            device = module_device(net)
            feats = torch.cat([net(chunk.to(device, non_blocking=True)) for chunk in flat.split(self.chunk_size)])
        return feats.reshape(*lead, *feats.shape[1:]).to(images.device)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # cameras served by one (frozen, hence identical) backbone go through it in one
        # batch: in a rollout that is one forward pass per step instead of one per camera
        groups: dict[int, list[int]] = {}
        for i, cam in enumerate(self.cameras):
            groups.setdefault(id(self.backbones[cam]), []).append(i)
        for members in groups.values():
            images = []
            for i in members:
                if self.in_keys[i] not in next_tensordict.keys(include_nested=True):
                    raise KeyError(f"VFMEncoder: input has no entry {self.in_keys[i]!r}")
                images.append(self._as_float_chw(next_tensordict.get(self.in_keys[i]), self.in_keys[i]))
            if len({img.shape for img in images}) > 1:  # different sizes: one camera at a time
                feats = [self._features(self.cameras[i], img) for i, img in zip(members, images)]
            else:
                feats = self._features(self.cameras[members[0]], torch.stack(images)).unbind(0)
            for i, feat in zip(members, feats):
                next_tensordict.set(self.out_keys[i], feat)
                if not self.keep_pixels:
                    next_tensordict.del_(self.in_keys[i])
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for cam, in_key, out_key in zip(self.cameras, self.in_keys, self.out_keys):
            spec = observation_spec[in_key]
            shape = spec.shape
            if spec.dtype == torch.uint8:
                batch, (height, width) = shape[:-3], shape[-3:-1]
            else:
                batch, (height, width) = shape[:-3], shape[-2:]
            c, h, w = self.backbones[cam].output_shape(height, width)
            observation_spec[out_key] = Unbounded(
                shape=(*batch, c, h, w), dtype=torch.float32, device=spec.device
            )
            if not self.keep_pixels:
                del observation_spec[in_key]
        return observation_spec
