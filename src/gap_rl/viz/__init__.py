"""Seeing the anchors: keypoint overlays, videos and their sources.

>>> from gap_rl.viz import KeypointPredictor, clip_from_demo, predict_clip, render_clip
>>> predictor = KeypointPredictor.from_checkpoint("runs/gap/adapter")
>>> clip = clip_from_demo("demos/lift.hdf5", demo=0)
>>> render_clip(clip, predict_clip(clip, predictor), "lift_demo0.mp4")

The same from a shell: ``python -m gap_rl.viz demo --data demos/lift.hdf5 --adapter
runs/gap/adapter --out lift_demo0.mp4`` (see docs/viz.md).
"""

from gap_rl.viz.media import count_frames, read_video, save_frames, save_png, save_video
from gap_rl.viz.overlay import (
    MASK_STYLES,
    PALETTE,
    draw_camera,
    group_colour,
    keypoint_groups,
    keypoints_to_canvas,
    label_panel,
    render_episode,
    render_frame,
)
from gap_rl.viz.predictor import KeypointPredictor, weights_from_meta
from gap_rl.viz.render import clip_entities, clip_report, predict_clip, render_clip
from gap_rl.viz.sources import (
    Clip,
    clip_from_demo,
    clip_from_env,
    clip_from_tensordict,
    clip_from_video,
    rollout_env,
)

__all__ = [
    "MASK_STYLES",
    "PALETTE",
    "Clip",
    "KeypointPredictor",
    "clip_entities",
    "clip_from_demo",
    "clip_from_env",
    "clip_from_tensordict",
    "clip_from_video",
    "clip_report",
    "count_frames",
    "draw_camera",
    "group_colour",
    "keypoint_groups",
    "keypoints_to_canvas",
    "label_panel",
    "predict_clip",
    "read_video",
    "render_clip",
    "render_episode",
    "render_frame",
    "rollout_env",
    "save_frames",
    "save_png",
    "save_video",
    "weights_from_meta",
]
