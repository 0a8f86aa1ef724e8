"""`python -m mavlink_dialect generate [--force]`: generate the dialect's C and Python code into
build/mavlink (the Makefile's `dialect` target calls this)."""

import argparse
import sys

from . import generate, is_current


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mavlink_dialect",
                                     description="Generate the blimp MAVLink dialect with mavgen.")
    sub = parser.add_subparsers(dest="cmd", required=True)
    gen = sub.add_parser("generate", help="generate C headers and the Python module into build/")
    gen.add_argument("--force", action="store_true", help="regenerate even when up to date")
    args = parser.parse_args(argv)
    if args.cmd == "generate":
        fresh = not args.force and is_current()
        try:
            out = generate(force=args.force)
        except Exception as exc:  # mavgen reports schema errors as exceptions or False
            print(f"error: dialect generation failed: {exc}", file=sys.stderr)
            return 1
        print(f"dialect {'up to date' if fresh else 'generated'}: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
