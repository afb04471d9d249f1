"""Old home of the ``gap-viz`` command; it lives in :mod:`gap_rl.cli.viz`."""

from gap_rl.cli.viz import COMMANDS, RANDOM_BANNER, build_parser, main

__all__ = ["COMMANDS", "RANDOM_BANNER", "build_parser", "main"]
