"""`make bench`: run every bench/bench_*.py in turn; each prints one result line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    scripts = sorted(HERE.glob("bench_*.py"))
    failed = 0
    for script in scripts:
        proc = subprocess.run([sys.executable, str(script)], cwd=HERE.parent, text=True,
                              capture_output=True)
        line = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
        if proc.returncode != 0 or not line:
            failed += 1
            print(f"{script.stem}: FAILED (exit {proc.returncode}) {proc.stderr.strip()[-500:]}")
        else:
            print(line)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
