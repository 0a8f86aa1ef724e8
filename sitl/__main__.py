"""`python -m sitl run ...` = `blimp-sitl run ...` (sitl/cli.py)."""

import sys

from sitl.cli import main

sys.exit(main())
