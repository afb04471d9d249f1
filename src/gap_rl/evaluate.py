"""``python -m gap_rl.evaluate`` = ``gap-evaluate``; the command is :mod:`gap_rl.cli.evaluate`."""

import sys

from gap_rl.cli.evaluate import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
