import sys

from gap_rl.cli.viz import main

sys.exit(main())
