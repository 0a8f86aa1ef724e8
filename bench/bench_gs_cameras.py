"""The ground station's loop with many cameras (issue 17): `GroundStation.run` for --seconds of
real time with N cameras at 30 fps (--cameras, default 12) and no radio, detecting inline in the
event loop (detect_workers 0) and then in worker threads (--workers, default 2). Each camera
serves frames rendered by the simulator's renderer (the swarm in two rows, so each camera sees
a few blimps; several noise variants, so no frame repeats its predecessor). Prints one line per
setting: control steps per second (the schedule asks 20), the loop's p99 and longest gap
between ticks (the operator UI's state and the sticks wait on it), frames taken into the
pipeline per camera and second, and the CPU time per frame.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from groundstation.app import GroundStation  # noqa: E402
from groundstation.config import sitl_config  # noqa: E402
from groundstation.pilot import ManualInput  # noqa: E402
from sitl.camera import Cameras  # noqa: E402
from sitl.frames import euler_to_quat, quat_to_rotmat  # noqa: E402
from sitl.params import CameraParams  # noqa: E402

VARIANTS = 4


def rendered(n: int) -> list[list[np.ndarray]]:
    """VARIANTS frames per camera: n blimps in two rows facing north, 1.5 m apart."""
    cams = Cameras(CameraParams(), n, np.random.default_rng(1), list(range(1, n + 1)), "tinted")
    pos = np.array([[10.0 - 1.6 * (k // 2), 4.0 + 0.8 * (k % 2) - 0.4, -1.2] for k in range(n)])
    rot = quat_to_rotmat(euler_to_quat(np.zeros(n), np.zeros(n), np.full(n, 0.05)))
    out = [[] for _ in range(n)]
    for _ in range(VARIANTS):
        cams.render(pos, rot)
        for k in range(n):
            out[k].append(cams.frames[k].copy())
    return out


class ClockCamera:
    """A 30 fps camera: frame number from the clock, cycling through its rendered frames."""

    def __init__(self, frames: list[np.ndarray], clock, fps: float = 30.0):
        self.frames, self.clock, self.fps, self.t0 = frames, clock, fps, clock()

    def latest(self):
        seq = int((self.clock() - self.t0) * self.fps) + 1
        return seq, self.clock(), self.frames[seq % len(self.frames)]


def fly(n: int, workers: int, seconds: float, frames) -> str:
    cfg = sitl_config(n, tinted=True)
    clock = time.monotonic
    cams = {k + 1: ClockCamera(frames[k], clock) for k in range(n)}
    gs = GroundStation(cfg, operator=ManualInput(), links={}, cameras=cams, clock=clock,
                       detect_workers=workers, console=False)
    ticks: list[float] = []
    tick = gs.tick

    def timed(now=None):
        ticks.append(clock())
        tick(now)
    gs.tick = timed
    cpu0 = time.process_time()
    stats = asyncio.run(gs.run(seconds))
    cpu = time.process_time() - cpu0
    gaps = np.diff(ticks) * 1e3
    return (f"{n} cameras, {workers} detection workers: {stats.control_steps / seconds:.1f} "
            f"control steps/s, tick gap p99 {np.percentile(gaps, 99):.1f} ms, longest "
            f"{gaps.max():.1f} ms, {stats.frames / seconds / n:.1f} frames/s per camera, "
            f"{1e3 * cpu / max(stats.frames, 1):.2f} ms CPU per frame")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    frames = rendered(args.cameras)
    lines = [fly(args.cameras, w, args.seconds, frames) for w in (0, args.workers)]
    print("gs cameras: " + "; ".join(lines) + " (2-core machine; bar: 20 control steps/s)")


if __name__ == "__main__":
    main()
