"""Old home of demo collection, kept so existing imports and ``python -m gap_rl.collect`` work.

The library is :mod:`gap_rl.data.collection` (``collect``, ``CollectReport``,
``env_args_for``); the command is :mod:`gap_rl.cli.collect` (``gap-collect``).
"""

import sys

from gap_rl.cli.collect import main
from gap_rl.data.collection import CollectReport, collect, env_args_for

__all__ = ["CollectReport", "collect", "env_args_for", "main"]

if __name__ == "__main__":
    sys.exit(main())
