"""Python side of the host board (firmware/boards/host/host_board.h) and of the firmware's entry
points, for tests that fly the whole firmware loop with exact, injected sensor values and time."""

from __future__ import annotations

import ctypes as C
import math

G = 9.80665
ROTORS = ("left", "right", "front", "rear")


class VehicleStatus(C.Structure):
    """Mirror of vehicle_status_t (firmware/modules/vehicle.h); checked by size at load."""
    _fields_ = [("time_us", C.c_uint64)] + [
        (n, C.c_float) for n in ("roll_rad", "pitch_rad", "yaw_rad", "roll_rate_rad_s",
                                 "pitch_rate_rad_s", "yaw_rate_rad_s", "height_m",
                                 "climb_rate_m_s", "accel_bias_m_s2", "range_m")] + [
        ("rotor", C.c_float * 4), ("battery_v", C.c_float), ("failsafe", C.c_uint16),
        ("estimator_health", C.c_uint8), ("mode", C.c_int), ("armed", C.c_bool),
        ("loop_time_max_us", C.c_uint16), ("loop_overruns", C.c_uint16),
        ("setpoints_rejected", C.c_uint16), ("loop_rate_hz", C.c_uint16)]


class Setpoint(C.Structure):
    """Mirror of commander_setpoint_t (firmware/modules/commander.h)."""
    _fields_ = [("mode", C.c_int)] + [(n, C.c_float) for n in (
        "force_x_n", "force_z_n", "torque_z_nm", "pitch_rad", "height_m")]


HOLD, OPERATOR, FOLLOWER = 0, 1, 2


class Board:
    """One firmware instance on the host board, stepped at its loop rate."""

    def __init__(self, lib: C.CDLL, t0_s: float = 1.0):
        self.lib = lib
        lib.vehicle_sizeof_status.restype = C.c_size_t
        assert lib.vehicle_sizeof_status() == C.sizeof(VehicleStatus), "vehicle_status_t changed"
        lib.vehicle_status.restype = C.POINTER(VehicleStatus)
        lib.fw_loop_period_us.restype = C.c_uint32
        lib.host_set_time_us.argtypes = [C.c_uint64]
        lib.fw_init.argtypes = [C.c_uint64]
        lib.fw_step.argtypes = [C.c_uint64]
        lib.host_set_altimeter.argtypes = [C.c_float, C.c_bool]
        lib.host_set_battery_v.argtypes = [C.c_float]
        lib.commander_arm.argtypes = [C.c_bool, C.c_uint64]
        lib.commander_arm.restype = C.c_bool
        lib.commander_setpoint.argtypes = [C.POINTER(Setpoint), C.c_uint64]
        lib.commander_setpoint.restype = C.c_int
        lib.commander_link_activity.argtypes = [C.c_uint64]
        lib.host_board_reset()
        self._noise = 1
        self.t_us = int(t0_s * 1e6)
        lib.host_set_time_us(self.t_us)
        lib.host_set_battery_v(4.0)
        lib.fw_init(self.t_us)
        self.period_us = lib.fw_loop_period_us()
        self.level()

    # sensors
    def level(self, gyro=(0.0, 0.0, 0.0)):
        self.imu(gyro, (0.0, 0.0, -G))

    def imu(self, gyro, accel, ok: bool = True):
        self.lib.host_set_imu((C.c_float * 3)(*gyro), (C.c_float * 3)(*accel), C.c_bool(ok))

    def altimeter(self, range_m: float, valid: bool = True):
        self.lib.host_set_altimeter(range_m, valid)

    # time
    @property
    def t_s(self) -> float:
        return self.t_us / 1e6

    def step(self, n: int = 1, range_m: float | None = None, each=None, noise_m: float = 0.003):
        """n loop iterations; a new altimeter reading each iteration when range_m is given, with a
        deterministic +-noise_m jitter (a real VL53L1X never repeats a reading for seconds, and
        the estimator's stuck-sensor detector knows it); each(board) runs before every
        iteration."""
        for _ in range(n):
            self.t_us += self.period_us
            self.lib.host_set_time_us(self.t_us)
            if each is not None:
                each(self)
            if range_m is not None:
                self._noise = (self._noise * 1103515245 + 12345) % 2**31
                self.altimeter(range_m + noise_m * (2.0 * self._noise / 2**31 - 1.0))
            self.lib.fw_step(self.t_us)

    def run_for(self, seconds: float, **kw):
        self.step(int(round(seconds * 1e6 / self.period_us)), **kw)

    # commands
    def arm(self, arm: bool = True) -> bool:
        return self.lib.commander_arm(arm, self.t_us)

    def setpoint(self, mode=OPERATOR, fx=0.0, fz=0.0, yaw=0.0, pitch=0.0, height=0.0) -> int:
        sp = Setpoint(mode, fx, fz, yaw, pitch, height)
        self.lib.commander_link_activity(self.t_us)
        return self.lib.commander_setpoint(C.byref(sp), self.t_us)

    # outputs
    @property
    def status(self) -> VehicleStatus:
        return self.lib.vehicle_status().contents

    def rotors(self) -> dict[str, float]:
        out = (C.c_float * 4)()
        self.lib.host_rotors_get(out)
        return dict(zip(ROTORS, list(out), strict=True))


def finite(x: float) -> bool:
    return math.isfinite(x)
