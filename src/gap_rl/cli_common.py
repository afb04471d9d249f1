"""Old home of the shared backbone arguments; they live in :mod:`gap_rl.cli._common`."""

from gap_rl.cli._common import add_backbone_args, backbone_config

__all__ = ["add_backbone_args", "backbone_config"]
