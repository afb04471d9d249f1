from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torchrl.envs import CatFrames, Compose, UnsqueezeTransform


def frame_history(keys_and_event_dims: Sequence[tuple[NestedKey, int]], history: int = 2) -> Compose:
    """Stack the last ``history`` steps of each key along a new leading time dim.

    ``(key, event_dims)`` pairs: 3 for feature maps ``[C, h, w]`` -> ``[history, C, h, w]``,
    3 for images ``[H, W, 3]``, 1 for vectors ``[D]`` -> ``[history, D]``. At reset the first
    frame is repeated, as the training windows do.
    """
    steps = []
    for key, event_dims in keys_and_event_dims:
        dim = -(event_dims + 1)
        steps.append(UnsqueezeTransform(dim, in_keys=[key]))
        steps.append(CatFrames(N=history, dim=dim, in_keys=[key], padding="same"))
    return Compose(*steps)
