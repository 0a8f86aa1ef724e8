"""Lockstep is bit-for-bit (DESIGN.md contract 5, issue 4): the same scenario and seed, flown by
the real firmware with an in-process ground station over the lossy telemetry radio, gives
byte-identical ground-truth logs and camera frames whether it runs as fast as possible or paced
by the real-time clock at 20x; another seed gives another log.
"""

from __future__ import annotations

import hashlib

from sitl.clock import Clock
from sitl.world import World

from .conftest import GroundStation, needs_firmware


def flight(tmp_path, name: str, seed: int, speedup: float) -> tuple[bytes, str]:
    log = tmp_path / f"{name}.csv"
    frames = hashlib.sha256()
    with World(3, seed=seed, scenario="triangle", radio="telemetry57600", log_path=log) as world:
        stations = [GroundStation(world, k) for k in (1, 2, 3)]
        clock = Clock(speedup)
        for tick in range(400):                       # 8 s in 20 ms ground-station ticks
            for k, gs in enumerate(stations):
                gs.pump()
                if tick % 50 == 0:
                    gs.heartbeat()
                if tick == 10:
                    gs.arm()
                if tick > 20:
                    gs.follower_setpoint(height_m=1.0 + 0.2 * k, pitch_rad=0.05,
                                         torque_z_nm=0.002 * (k - 1))
            world.step(0.02)
            if tick % 25 == 0:
                for k in (1, 2, 3):
                    frames.update(world.camera_frame(k)[0].tobytes())
            clock.wait_until(world.time_us)
    return log.read_bytes(), frames.hexdigest()


@needs_firmware
def test_same_seed_gives_identical_logs_at_any_speedup(tmp_path):
    fast_log, fast_frames = flight(tmp_path, "max", seed=21, speedup=float("inf"))
    paced_log, paced_frames = flight(tmp_path, "paced", seed=21, speedup=20.0)
    other_log, _ = flight(tmp_path, "other", seed=22, speedup=float("inf"))
    rows = [line.split(",") for line in fast_log.decode().splitlines() if line.startswith("pose")]
    assert len(rows) == 3 * 401                        # 50 Hz for 8 s, from t = 0, 3 blimps
    z = [float(r[5]) for r in rows]
    assert max(z) - min(z) > 0.05                      # the firmware really flew them
    assert fast_log == paced_log
    assert fast_frames == paced_frames
    assert other_log != fast_log
