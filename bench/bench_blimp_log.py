"""`blimp-log summary` throughput (issue 9) on a large tlog, next to pymavlink's mavlogdump.py -q on
the same file in the same run: MB/s, messages/s, the ratio, and the peak memory of blimp-log.
The log is a host-board firmware flight (tests/tools/hostflight.py) repeated with shifted
timestamps into build/bench/ (BLIMP_LOG_BENCH_MB, default 64). Prints one line.
"""

from __future__ import annotations

import json
import os
import resource
import struct
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import mavlink_dialect  # noqa: E402
from tools.blimp_log import pymavlink_shim  # noqa: E402

OUT = REPO / "build" / "bench"


def flight_frames() -> list[tuple[int, bytes]]:
    import ctypes

    from tests.firmware.conftest import LIB, build_firmware
    from tests.tools.hostflight import fly

    build_firmware("fw-host")
    return fly(ctypes.CDLL(str(LIB)), mavlink_dialect.load(), OUT / "blimp_log_flight.tlog").frames


def big_log(megabytes: int) -> Path:
    path = OUT / f"blimp_log_{megabytes}MB.tlog"
    if path.exists() and path.stat().st_size >= megabytes << 20:
        return path
    OUT.mkdir(parents=True, exist_ok=True)
    frames = flight_frames()
    period_us = frames[-1][0] - frames[0][0] + 10_000
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        k = 0
        while f.tell() < megabytes << 20:
            shift = k * period_us
            f.write(b"".join(struct.pack(">Q", t + shift) + frame for t, frame in frames))
            k += 1
    tmp.rename(path)
    return path


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr[-500:]}")
    return dt, proc.stdout


def main() -> None:
    megabytes = int(os.environ.get("BLIMP_LOG_BENCH_MB", "64"))
    path = big_log(megabytes)
    size_mb = path.stat().st_size / 1e6
    dt_ours, out = timed([sys.executable, "-m", "tools.blimp_log", "summary", "-q", "--json",
                          str(path)])
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    records = json.loads(out)["file"]["records"]
    shim = pymavlink_shim.write()
    env = {**os.environ, "PYTHONPATH": str(shim)}
    mavlogdump = Path(sys.executable).parent / "mavlogdump.py"
    dt_theirs, _ = timed([sys.executable, str(mavlogdump), "-q", "--dialect", "blimp",
                          str(path)], env=env)
    print(f"blimp_log: summary of {size_mb:.0f} MB ({records:,} msgs) {size_mb / dt_ours:.2f} MB/s "
          f"{records / dt_ours:,.0f} msgs/s, peak RSS {peak_mb:.0f} MB; mavlogdump.py -q "
          f"{size_mb / dt_theirs:.2f} MB/s; summary is {dt_theirs / dt_ours:.2f}x mavlogdump's "
          f"speed (same file, same run)")


if __name__ == "__main__":
    main()
