"""Helpers for the simulator tests: the firmware's availability (computed from the real SITL
library, built by `make fw-sitl`), an in-process ground station speaking MAVLink 2 over a World's
byte pipe, and small `wait_until_*` helpers so that scenario tests read like flight scripts.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

import mavlink_dialect  # noqa: E402
from sitl import firmware  # noqa: E402


def _firmware_problem() -> str | None:
    try:
        path = firmware.build()
    except firmware.FirmwareMissing as exc:
        return f"SITL firmware library does not build: {exc}"
    missing = firmware.missing_entry_points(path)
    return f"firmware entry points missing from {path}: {', '.join(missing)}" if missing else None


FIRMWARE_PROBLEM = _firmware_problem()
needs_firmware = pytest.mark.skipif(FIRMWARE_PROBLEM is not None,
                                    reason=FIRMWARE_PROBLEM or "")


class GroundStation:
    """A minimal ground station on one blimp's pipe: heartbeats, commands, setpoints; it keeps
    the latest message of each type it receives."""

    def __init__(self, world, sysid: int, wired: bool = False):
        self.dialect = mavlink_dialect.load()
        self.world = world
        self.sysid = sysid
        self.pipe = world.wired(sysid) if wired else world.link(sysid)
        pipe = self.pipe

        class _Out:
            def write(self, data: bytes) -> None:
                pipe.write(data)

        self.mav = self.dialect.MAVLink(_Out(), srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.seq = 0

    def pump(self) -> None:
        for msg in self.mav.parse_buffer(self.pipe.read()) or []:
            name = msg.get_type()
            self.latest[name] = msg
            self.counts[name] = self.counts.get(name, 0) + 1

    def heartbeat(self) -> None:
        d = self.dialect
        self.mav.heartbeat_send(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def arm(self) -> None:
        d = self.dialect
        self.mav.command_long_send(self.sysid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                   1, 0, 0, 0, 0, 0, 0)

    def follower_setpoint(self, height_m: float, pitch_rad: float = 0.0,
                          torque_z_nm: float = 0.0) -> None:
        d = self.dialect
        self.seq = (self.seq + 1) & 0xFFFF
        self.mav.blimp_setpoint_send(self.world.time_us // 1000 & 0xFFFFFFFF, self.sysid, 1,
                                     d.BLIMP_SETPOINT_MODE_FOLLOWER, 0.0, 0.0, torque_z_nm,
                                     pitch_rad, height_m, self.seq)


def fly(world, stations, seconds: float, setpoint=None, rate_hz: float = 20.0) -> None:
    """Advance the world, each station sending a heartbeat at 1 Hz and `setpoint(gs)` (if given)
    at rate_hz, and reading what arrives."""
    period_us = int(1e6 / rate_hz)
    end = world.time_us + int(seconds * 1e6)
    while world.time_us < end:
        for gs in stations:
            if world.time_us % 1_000_000 < period_us:
                gs.heartbeat()
            if setpoint is not None:
                setpoint(gs)
            gs.pump()
        world.run_until(world.time_us + period_us)


def wait_until(world, predicate, timeout_s: float, stations=(), setpoint=None) -> float:
    """Fly until predicate() is true; returns the simulated time it took. Fails on timeout."""
    start = world.time_us
    while not predicate():
        if world.time_us - start > timeout_s * 1e6:
            raise AssertionError(f"condition not met within {timeout_s} s of simulated time")
        fly(world, stations, 0.05, setpoint)
    return (world.time_us - start) * 1e-6


def wait_until_armed(world, gs, timeout_s: float = 3.0) -> float:
    gs.arm()

    def armed() -> bool:
        st = gs.latest.get("BLIMP_STATE")
        return st is not None and st.armed == 1

    return wait_until(world, armed, timeout_s, [gs])


def altimeter_height_m(world) -> np.ndarray:
    """(N,) ground-truth height of each altimeter above the floor (what the firmware holds)."""
    return -world.af.point_world(world.params.altimeter.position_m)[:, 2]


def wait_until_height(world, stations, target_m: float, tol_m: float, timeout_s: float,
                      setpoint) -> float:
    return wait_until(world, lambda: bool(np.all(np.abs(altimeter_height_m(world) - target_m)
                                                 < tol_m)), timeout_s, stations, setpoint)

