"""The GAP adapter and the two-camera concatenation as TorchRL transforms and modules.

``KeypointEncoder`` runs each camera's adapter on that camera's frozen-backbone
features; ``CatKeypoints`` joins the cameras' keypoints in a fixed order. With
:class:`~gap_rl.transforms.VFMEncoder` in front they make the evaluation pipeline an
ordinary composition::

    TransformedEnv(env, Compose(VFMEncoder(backbone, cams), KeypointEncoder(adapters),
                                CatKeypoints(cams)))

The policy's :class:`~gap_rl.policy.ObservationEncoder` trains the same adapters as
TensorDict modules (:func:`adapter_modules`, the function the transform runs too) and
joins them with the same concatenation (:func:`cat_cameras`), then reads the joined key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import CatTensors, Transform

from gap_rl.devices import module_device

#: the leaf an adapter writes under its camera: keypoints ``[..., K, 2]`` or a vector ``[..., D]``
KEYPOINTS, EMBEDDING = "keypoints", "embedding"


def output_leaf(adapter: nn.Module) -> str:
    """``"keypoints"`` for modules that return ``[..., K, 2]`` (they have ``num_keypoints``),
    ``"embedding"`` for the vector poolers (AFA, average pooling). A module that wraps a
    pooler (the end-to-end encoder's ``.pooler``) answers for its pooler."""
    adapter = getattr(adapter, "pooler", adapter)
    return KEYPOINTS if hasattr(adapter, "num_keypoints") else EMBEDDING


def adapter_modules(adapters: Mapping[str, nn.Module], in_key: NestedKey = "features",
                    out_key: NestedKey = KEYPOINTS) -> TensorDictSequential:
    """Each camera's adapter as a ``TensorDictModule`` ``(cam, in_key) -> (cam, out_key)``,
    composed in the mapping's order. Adapters take any leading dims."""
    return TensorDictSequential(*[
        TensorDictModule(adapter, in_keys=[(cam, in_key)], out_keys=[(cam, out_key)])
        for cam, adapter in adapters.items()
    ])


def apply_adapters(adapters: Mapping[str, nn.Module], td: TensorDictBase, in_key: NestedKey,
                   out_key: NestedKey) -> TensorDictBase:
    """Write ``(cam, out_key) = adapters[cam]((cam, in_key))`` for every camera, in place."""
    present = td.keys(include_nested=True)
    for cam in adapters:
        if (cam, in_key) not in present:
            raise KeyError(f"no entry {(cam, in_key)!r} to run camera {cam!r}'s adapter on")
    return adapter_modules(adapters, in_key, out_key)(td)


class KeypointEncoder(Transform):
    """Per-camera adapters on frozen features: ``(cam, in_key) -> (cam, out_key)``.

    Inside an env the adapters are frozen: they run in eval mode and without autograd, so a
    rollout never trains them (their ``requires_grad`` is left as the caller set it: the
    policy may share these modules and keep training them). Keypoint adapters write
    ``[..., K, 2]``; the baselines' poolers (AFA, average pooling) can be used the same way
    with a vector ``out_key`` such as ``"embedding"``.
    The observation spec gains each output's shape, probed once from the input spec.

    Args:
        adapters: camera name -> adapter module.
        in_key / out_key: the leaf keys under each camera.
    """

    def __init__(self, adapters: Mapping[str, nn.Module], *, in_key: str = "features", out_key: str = "keypoints"):
        if not adapters:
            raise ValueError("KeypointEncoder needs at least one camera's adapter")
        cams = list(adapters)
        super().__init__(in_keys=[(c, in_key) for c in cams], out_keys=[(c, out_key) for c in cams])
        self.adapters = nn.ModuleDict({c: adapters[c] for c in cams})
        self.adapters.eval()
        self.cameras = cams
        self.in_leaf, self.out_leaf = in_key, out_key

    def train(self, mode: bool = True):  # frozen inside an env whatever the caller asks
        super().train(mode)
        self.adapters.eval()
        return self

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        """Runs on the adapters' device; the outputs land on the input's device (the env's)."""
        device = module_device(self.adapters)
        inputs = next_tensordict.select(*self.in_keys, strict=False)
        with torch.no_grad():
            out = apply_adapters(self.adapters, inputs.to(device), self.in_leaf, self.out_leaf)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            next_tensordict.set(out_key, out.get(out_key).to(next_tensordict.get(in_key).device))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for cam, in_key, out_key in zip(self.cameras, self.in_keys, self.out_keys):
            spec = observation_spec[in_key]
            feature_dims = spec.shape[-3:]
            with torch.no_grad():
                probe = self.adapters[cam](torch.zeros(1, *feature_dims, device=spec.device))
            observation_spec[out_key] = Unbounded(shape=(*spec.shape[:-3], *probe.shape[1:]), dtype=probe.dtype,
                                                  device=spec.device)
        return observation_spec


class CatKeypoints(CatTensors):
    """The cameras' keypoints joined in the given order: ``[..., sum of K, 2]`` at ``out_key``.

    Keypoint ``i`` of camera ``j`` lands at row ``sum(K of cameras before j) + i``. The
    per-camera entries stay (the policy's encoder and the overlays read them).
    """

    def __init__(self, cameras: Sequence[str], *, in_key: str = "keypoints", out_key: NestedKey = "keypoints"):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("CatKeypoints needs at least one camera")
        # TorchRL's CatTensors sorts its in_keys by default; the camera order is the contract here
        super().__init__(in_keys=[(c, in_key) for c in cameras], out_key=out_key, dim=-2, del_keys=False,
                         sort=False)
        self.cameras = cameras


def cat_cameras(cameras: Sequence[str], leaf: str = KEYPOINTS, out_key: NestedKey | None = None) -> CatTensors:
    """The cameras' ``leaf`` entries joined in camera order at ``out_key`` (default: ``leaf``):
    :class:`CatKeypoints` for keypoints, a concatenation on the last dim for vectors."""
    out_key = leaf if out_key is None else out_key
    if leaf == KEYPOINTS:
        return CatKeypoints(cameras, in_key=leaf, out_key=out_key)
    cameras = list(cameras)
    return CatTensors(in_keys=[(c, leaf) for c in cameras], out_key=out_key, dim=-1, del_keys=False, sort=False)
