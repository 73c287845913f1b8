"""``python -m renderer``: the same command line as ``renderer``."""

import sys

from renderer.cli import main

sys.exit(main())
