"""Instructions per firmware main-loop iteration (estimation + link + failsafe + control + mixer,
with one BLIMP_SETPOINT arriving and handled every iteration), counted by valgrind's callgrind on
the host build (-O2, the host flags of firmware/firmware.mk): repeatable whatever the machine load.
Unkeyed, and keyed (signed setpoint in, signed telemetry out: DESIGN.md contract 6).
Budget (firmware-core issue): <= 20,000; bars of issue 18: <= 5,000 unkeyed, <= 10,000 keyed.
Prints one line."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
N = 2000
WARMUP = 300          # iterations the driver runs before arming, also counted
BUDGET = 20_000
BAR_UNKEYED = 5_000   # issue 18
BAR_KEYED = 10_000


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
        print("bench_firmware_loop: valgrind not installed (make setup installs it)")
        return 1
    subprocess.run(["make", "-s", "--no-print-directory", "fw-host"], cwd=REPO, check=True)
    exe = REPO / "build" / "bench" / "fw_loop"
    exe.parent.mkdir(parents=True, exist_ok=True)
    cflags = ["-std=c11", "-O2", "-g", "-fno-math-errno", "-Ifirmware", "-Ibuild/firmware/gen",
              "-isystem", "build/mavlink/c"]
    subprocess.run(["gcc", *cflags, "-o", str(exe), "bench/fw_loop_driver.c", *sources(), "-lm"],
                   cwd=REPO, check=True)
    plain = per_iteration(exe, "unsigned")
    keyed = per_iteration(exe, "signed")

    def verdict(x: float, bar: int) -> str:
        return f"{'within' if x <= bar else 'OVER'} bar {bar:,}"
    print(f"firmware_loop: {plain:,.0f} instructions per main-loop iteration unkeyed "
          f"({verdict(plain, BAR_UNKEYED)}), {keyed:,.0f} keyed ({verdict(keyed, BAR_KEYED)}: "
          f"signed setpoint in, signed telemetry out; budget {BUDGET:,}) (callgrind, host -O2, "
          f"{N + WARMUP} iterations)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
