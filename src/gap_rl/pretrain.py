"""``python -m gap_rl.pretrain`` = ``gap-pretrain``; the command is :mod:`gap_rl.cli.pretrain`."""

import sys

from gap_rl.cli.pretrain import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
