"""``python -m gap_rl.train`` = ``gap-train``; the command is :mod:`gap_rl.cli.train`."""

import sys

from gap_rl.cli.train import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
