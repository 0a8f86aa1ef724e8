"""A short flight of the real firmware on the host board, recorded as a .tlog (issue 9 tests).

A pymavlink ground station (sysid 255) arms the blimp, changes a parameter, flies setpoints, stops
them (setpoint-timeout failsafe), announces a leader switch, loses the radio downlink for 1.5 s and
disarms. Every frame in both directions is written with its simulated time in the tlog format
(8-byte big-endian microseconds + the frame's own bytes, as pymavlink's mavlogfile writes).
"""

from __future__ import annotations

import ctypes
import struct
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from tests.firmware import linkbus as lb

EPOCH_US = 1_767_225_600 * 10**6     # 2026-01-01 00:00:00 UTC: simulated time 0
G = 9.80665
SWITCH_FROM, SWITCH_TO = 1, 2
PARAMS_TOML = Path(__file__).resolve().parents[2] / "firmware" / "params.toml"


def param_default(name: str) -> float:
    """The firmware's default of a parameter, from its one definition (firmware/params.toml)."""
    table = tomllib.loads(PARAMS_TOML.read_text())["param"]
    return float(next(p["default"] for p in table if p["name"] == name))


PARAM = "TEL_ATT_HZ"                  # the parameter the flight changes, and to what
PARAM_NEW = 20.0 if param_default(PARAM) != 20.0 else 10.0


@dataclass
class Flight:
    """The recorded file and, beside it, every frame written: (timestamp [us], frame bytes)."""
    path: Path
    frames: list[tuple[int, bytes]] = field(default_factory=list)


class Recorder:
    def __init__(self, lib, dialect, path: Path):
        self.blimp = lb.Blimp(lb.bind(lib), dialect)
        self.lib = lib
        self.dialect = dialect
        self.gcs = lb.gcs(dialect)
        self.flight = Flight(path)
        self._out = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.downlink = True
        self.range_m = 1.0
        self.yaw_rate_rad_s = 0.0
        self.sp_seq = 0
        lib.host_set_imu.argtypes = [ctypes.POINTER(ctypes.c_float)] * 2 + [ctypes.c_bool]
        lib.host_set_altimeter.argtypes = [ctypes.c_float, ctypes.c_bool]
        lib.host_set_battery_v.argtypes = [ctypes.c_float]

    @property
    def t_s(self) -> float:
        return self.blimp.now_us / 1e6

    def write(self, frame: bytes) -> None:
        t_us = EPOCH_US + self.blimp.now_us
        self._out.write(struct.pack(">Q", t_us) + frame)
        self.flight.frames.append((t_us, bytes(frame)))

    def send(self, frame: bytes) -> None:
        self.write(frame)
        self.blimp.inject(frame)

    def sensors(self) -> None:
        f3 = ctypes.c_float * 3
        self.lib.host_set_imu(f3(0.0, 0.0, self.yaw_rate_rad_s), f3(0.0, 0.0, -G), True)
        self.lib.host_set_battery_v(4.0)
        # a real laser never repeats a reading: a small deterministic jitter
        jitter = 0.002 * ((self.blimp.now_us // 10_000) % 5 - 2)
        self.lib.host_set_altimeter(self.range_m + jitter, True)

    def step(self) -> None:
        self.sensors()
        self.blimp.step(steps=1)
        msgs = self.blimp.recv(lb.RADIO)
        self.blimp.take(lb.WIRED)
        if self.downlink:
            for m in msgs:
                self.write(m.get_msgbuf())

    def role(self, epoch: int, leader: int, pending: int = 0) -> bytes:
        d = self.dialect
        ids = [1, 2, 3] + [0] * 13
        roles = [d.BLIMP_ROLE_FOLLOWER] * 3 + [0] * 13
        roles[leader - 1] = d.BLIMP_ROLE_LEADER
        follows = [0 if k + 1 == leader else leader for k in range(3)] + [0] * 13
        return self.gcs.blimp_swarm_role_encode(int(self.t_s * 1000), epoch, leader, 3, ids,
                                                roles, follows, pending).pack(self.gcs)

    def close(self) -> Flight:
        self._out.close()
        return self.flight


def fly(lib, dialect, path: Path) -> Flight:
    """12 s of simulated flight (100 Hz loop); see the module comment for the timeline."""
    d = dialect
    rec = Recorder(lib, dialect, path)
    rec.blimp.boot()
    mav = rec.gcs
    arm = d.MAV_CMD_COMPONENT_ARM_DISARM
    for k in range(1200):                      # k: loop iteration, 10 ms each
        t = k / 100
        if k % 100 == 50:                      # GCS heartbeat at 1 Hz
            rec.send(lb.heartbeat(d, mav))
        if k == 100:
            rec.send(mav.param_request_list_encode(1, 1).pack(mav))
        if k == 200:                           # the parameter change
            rec.send(lb.param_set(mav, PARAM, PARAM_NEW, d.MAV_PARAM_TYPE_REAL32))
        if k == 250:
            rec.send(lb.command(d, mav, arm, 1.0))
        if 300 <= k < 600 and k % 10 == 0:     # climb in operator mode
            rec.send(lb.setpoint(d, mav, force_x_n=0.02, force_z_n=-0.03, torque_z_nm=0.0,
                                 seq=rec.sp_seq))
            rec.sp_seq += 1
        if 800 <= k < 1100 and k % 10 == 0:    # after the failsafe: follower mode at 1.2 m
            rec.send(lb.setpoint(d, mav, mode=d.BLIMP_SETPOINT_MODE_FOLLOWER, force_x_n=0.0,
                                 force_z_n=0.0, torque_z_nm=0.0, pitch_rad=0.05, height_m=1.2,
                                 seq=rec.sp_seq))
            rec.sp_seq += 1
        if k % 100 == 0 and 300 <= k:          # swarm roles at 1 Hz; a switch at 7.5 s
            if k < 700:
                rec.send(rec.role(1, SWITCH_FROM))
            elif k == 700:
                rec.send(rec.role(1, SWITCH_FROM, pending=SWITCH_TO))
        if k == 750:
            rec.send(rec.role(2, SWITCH_TO))
        if k > 750 and k % 100 == 0:
            rec.send(rec.role(2, SWITCH_TO))
        if k == 1100:
            rec.send(lb.command(d, mav, arm, 0.0))
        rec.downlink = not (900 <= k < 1050)   # radio downlink lost 9.0 - 10.5 s
        rec.yaw_rate_rad_s = 0.2 if 400 <= k < 500 else 0.0   # a turn to the right
        rec.range_m = 1.0 + 0.2 * min(max(t - 3.0, 0.0), 3.0)   # the floor falls away 3 - 6 s
        rec.step()
    return rec.close()
