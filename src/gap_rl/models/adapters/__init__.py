"""Poolers between a backbone's feature map and the policy.

All take features ``[..., C, h, w]``. :class:`KeypointAdapter` returns keypoints
``[..., K, 2]``; the baselines return vectors ``[..., D]``. ``flat_dim`` is the size of
the output once flattened, which is what the policy's conditioning sees.
"""

from gap_rl.models.adapters.attentive_pooler import AttentivePooler
from gap_rl.models.adapters.avg_pool import GlobalAvgPool
from gap_rl.models.adapters.keypoint_adapter import KeypointAdapter
from gap_rl.models.adapters.spatial_softmax import SpatialSoftmax

__all__ = ["AttentivePooler", "GlobalAvgPool", "KeypointAdapter", "SpatialSoftmax"]
