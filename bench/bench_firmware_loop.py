"""Instructions per firmware main-loop iteration (estimation + control + mixer + handling one
BLIMP_SETPOINT message), counted by valgrind's callgrind on the host build (-O2, the host flags of
firmware/firmware.mk): repeatable whatever the machine load. Budget (issue 3): <= 20,000."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
N = 2000
BUDGET = 20_000


def sources() -> list[str]:
    out = subprocess.run(["make", "-s", "--no-print-directory", "-p", "-n", "fw-host"],
                         cwd=REPO, capture_output=True, text=True).stdout
    m = re.search(r"^FW_HOST_SRCS := (.*)$", out, re.M)
    assert m, "FW_HOST_SRCS not found in make's database"
    return m.group(1).split()


def main() -> int:
    if not shutil.which("valgrind"):
        print("bench_firmware_loop: valgrind not installed (make setup installs it)")
        return 1
    subprocess.run(["make", "-s", "--no-print-directory", "fw-host"], cwd=REPO, check=True)
    exe = REPO / "build" / "bench" / "fw_loop"
    exe.parent.mkdir(parents=True, exist_ok=True)
    cflags = ["-std=c11", "-O2", "-g", "-fno-math-errno", "-Ifirmware", "-Ibuild/firmware/gen",
              "-isystem", "build/mavlink/c"]
    subprocess.run(["gcc", *cflags, "-o", str(exe), "bench/fw_loop_driver.c", *sources(), "-lm"],
                   cwd=REPO, check=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--toggle-collect=bench_iteration", str(exe), str(N)],
                       cwd=REPO, check=True, capture_output=True)
        text = out.read_text()
    m = re.search(r"^summary:\s+(\d+)", text, re.M) or re.search(r"^totals:\s+(\d+)", text, re.M)
    assert m, "no instruction total in callgrind output"
    total = int(m.group(1))
    # bench_iteration runs 300 times before arming and N times after: count all of them.
    per_iter = total / (N + 300)
    verdict = "within" if per_iter <= BUDGET else "OVER"
    print(f"firmware_loop: {per_iter:,.0f} instructions per main-loop iteration "
          f"(callgrind, host -O2, {N + 300} iterations; budget {BUDGET:,}: {verdict})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
