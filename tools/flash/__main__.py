"""python -m tools.flash: the blimp-flash command (cli.py)."""
import sys

from tools.flash.cli import main

sys.exit(main())
