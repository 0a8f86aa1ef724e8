"""`python -m tools.blimp_log`: the blimp-log command (tools/blimp_log/cli.py, issue 9)."""

import sys

from tools.blimp_log.cli import main

sys.exit(main())
