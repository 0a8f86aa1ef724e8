"""What MAVLink 2 signing costs the firmware (DESIGN.md contract 6): instructions per main-loop
iteration with one signed BLIMP_SETPOINT in and signed telemetry out, against the same loop unkeyed,
counted by valgrind's callgrind on the host build (-O2). Prints one line."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
N = 2000
WARMUP = 300


def sources() -> list[str]:
    out = subprocess.run(["make", "-s", "--no-print-directory", "-p", "-n", "fw-host"],
                         cwd=REPO, capture_output=True, text=True).stdout
    m = re.search(r"^FW_HOST_SRCS := (.*)$", out, re.M)
    assert m, "FW_HOST_SRCS not found in make's database"
    return m.group(1).split()


def per_iteration(exe: Path, mode: str) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--toggle-collect=bench_iteration", str(exe), str(N), mode],
                       cwd=REPO, check=True, capture_output=True)
        text = out.read_text()
    m = re.search(r"^summary:\s+(\d+)", text, re.M) or re.search(r"^totals:\s+(\d+)", text, re.M)
    assert m, "no instruction total in callgrind output"
    return int(m.group(1)) / (N + WARMUP)


def main() -> int:
    if not shutil.which("valgrind"):
        print("bench_link_signing: valgrind not installed (make setup installs it)")
        return 1
    subprocess.run(["make", "-s", "--no-print-directory", "fw-host"], cwd=REPO, check=True)
    exe = REPO / "build" / "bench" / "link_signing"
    exe.parent.mkdir(parents=True, exist_ok=True)
    cflags = ["-std=c11", "-O2", "-g", "-fno-math-errno", "-Ifirmware", "-Ibuild/firmware/gen",
              "-isystem", "build/mavlink/c"]
    subprocess.run(["gcc", *cflags, "-o", str(exe), "bench/link_signing_driver.c", *sources(),
                    "-lm"], cwd=REPO, check=True)
    signed = per_iteration(exe, "signed")
    plain = per_iteration(exe, "unsigned")
    print(f"link_signing: {signed:,.0f} instructions per main-loop iteration keyed (signed "
          f"setpoint in, signed telemetry out) vs {plain:,.0f} unkeyed (callgrind, host -O2, "
          f"{N + WARMUP} iterations)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
