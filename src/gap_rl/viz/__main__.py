import sys

from gap_rl.viz.cli import main

sys.exit(main())
