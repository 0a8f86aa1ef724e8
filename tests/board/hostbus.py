"""Python side of the hostbus board (firmware/boards/hostbus/hostbus.h): the STM32F405 board's own
sensor drivers and storage records, compiled for the host (`make fw-hostbus`), over datasheet
models of the ICM-42688-P, BMI088, VL53L1X and the F405 flash; the whole portable firmware runs on
top, so a test sees what the blimp reports (STATUSTEXT, SYS_STATUS, BLIMP_STATE) and does."""

from __future__ import annotations

import ctypes as C
import math
import os
import subprocess
from pathlib import Path

from tests.firmware.hostboard import HOLD, Setpoint, VehicleStatus

REPO = Path(__file__).resolve().parents[2]
# BLIMP_HOSTBUS_VARIANT=hostbus-san: the ASan + UBSan build (test_hostbus_sanitized.py)
VARIANT = os.environ.get("BLIMP_HOSTBUS_VARIANT", "hostbus")
LIB = REPO / "build" / "firmware" / VARIANT / "libblimpfw_hostbus.so"
G = 9.80665

ICM42688, BMI088, VL53L1X = 1, 2, 4
DEV_IMU, DEV_IMU_GYRO, DEV_ALT = 0, 1, 2
(F_NONE, F_WRONG_ID, F_SILENT, F_TIMEOUT, F_FREEZE, F_NO_DRDY, F_NO_BOOT) = range(7)
# hal/sensor.h, and the words main_loop.c puts in STATUSTEXT for each
(OK, NO_ANSWER, WRONG_ID, BUS_TIMEOUT, NO_DATA, STUCK, OUT_OF_RANGE) = range(7)
FAULT_WORDS = {NO_ANSWER: "no answer", WRONG_ID: "wrong chip id", BUS_TIMEOUT: "bus timeout",
               NO_DATA: "no data-ready", STUCK: "stuck data", OUT_OF_RANGE: "out of range"}
SECTOR = 16384
FS_ESTIMATOR = 0x10
ATTITUDE_OK, HEIGHT_OK = 0x01, 0x02
SENSOR_GYRO, SENSOR_ACCEL, SENSOR_LASER = 0x01, 0x02, 0x100   # MAV_SYS_STATUS_SENSOR_*


class ImuSample(C.Structure):
    _fields_ = [("gyro_rad_s", C.c_float * 3), ("accel_m_s2", C.c_float * 3),
                ("time_us", C.c_uint64)]


class AltSample(C.Structure):
    _fields_ = [("range_m", C.c_float), ("time_us", C.c_uint64), ("valid", C.c_bool)]


_lib: C.CDLL | None = None


def load() -> C.CDLL:
    """Build (make fw-hostbus) and load the library once per process."""
    global _lib
    if _lib is None:
        target = "fw-hostbus-san" if VARIANT == "hostbus-san" else "fw-hostbus"
        proc = subprocess.run(["make", "--no-print-directory", "-s", target], cwd=REPO,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise AssertionError(f"make {target} failed:\n{proc.stdout}\n{proc.stderr}")
        lib = C.CDLL(str(LIB))
        u8, u16, u32, u64 = C.c_uint8, C.c_uint16, C.c_uint32, C.c_uint64
        sz, f = C.c_size_t, C.c_float
        sigs = {
            "hostbus_reset": ([], None), "hostbus_attach": ([u32], None),
            "hostbus_boot": ([], None),
            "hostbus_set_time_us": ([u64], None), "hostbus_fault": ([C.c_int, C.c_int, u32], None),
            "hostbus_imu_set": ([f * 3, f * 3], None), "hostbus_imu_noise": ([u32], None),
            "hostbus_range_set": ([f], None), "hostbus_icm_reg": ([u8], u8),
            "hostbus_bmi_acc_reg": ([u8], u8), "hostbus_bmi_gyro_reg": ([u8], u8),
            "hostbus_vl53_reg": ([u16], u8), "hostbus_bus_transfers": ([C.c_int], u32),
            "hostbus_serial_take": ([u8, C.c_char_p, sz], sz),
            "hostbus_serial_inject": ([u8, C.c_char_p, sz], sz),
            "hostbus_rotors_get": ([f * 4], None),
            "hostbus_flash_load": ([C.c_int, C.c_char_p], None),
            "hostbus_flash_read": ([C.c_int, C.c_char_p], None),
            "hostbus_flash_cut_after": ([C.c_int64], None), "hostbus_flash_cut": ([], C.c_bool),
            "hostbus_flash_events": ([], u64),
            "hal_time_us": ([], u64), "hal_imu_read": ([C.POINTER(ImuSample)], C.c_bool),
            "hal_imu_fault": ([], C.c_int),
            "hal_altimeter_read": ([C.POINTER(AltSample)], C.c_bool),
            "hal_altimeter_fault": ([], C.c_int),
            "hal_storage_load": ([C.c_int, C.c_char_p, sz], C.c_bool),
            "hal_storage_save": ([C.c_int, C.c_char_p, sz], C.c_bool),
            "fw_init": ([u64], None), "fw_step": ([u64], None), "fw_loop_period_us": ([], u32),
            "commander_arm": ([C.c_bool, u64], C.c_bool),
            "commander_setpoint": ([C.POINTER(Setpoint), u64], C.c_int),
            "commander_link_activity": ([u64], None),
            "vehicle_status": ([], C.POINTER(VehicleStatus)),
            "vehicle_sizeof_status": ([], sz),
            "params_init": ([], None), "params_load_result": ([], C.c_int),
            "params_save": ([], C.c_bool), "param_get": ([C.c_int], f),
            "param_set": ([C.c_int, f], C.c_bool), "param_find": ([C.c_char_p], C.c_int),
            "link_signing_active": ([], C.c_bool),
        }
        for name, (args, res) in sigs.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
        assert lib.vehicle_sizeof_status() == C.sizeof(VehicleStatus), "vehicle_status_t changed"
        _lib = lib
    return _lib


def vec(v) -> C.Array:
    return (C.c_float * 3)(*v)


class Blimp:
    """One firmware instance on the hostbus board: chips attached, the board's bring-up (the
    drivers' init against the models), fw_init, then main-loop steps at the loop rate."""

    def __init__(self, chips: int = ICM42688 | VL53L1X, boot_faults=(), noise: int = 2,
                 range_m: float = 1.0, dialect=None):
        self.lib = lib = load()
        lib.hostbus_reset()
        lib.hostbus_imu_noise(noise)
        lib.hostbus_range_set(range_m)
        lib.hostbus_attach(chips)
        for dev, fault, arg in boot_faults:
            lib.hostbus_fault(dev, fault, arg)
        t0 = lib.hal_time_us()
        lib.hostbus_boot()
        self.boot_us = lib.hal_time_us() - t0   # model time the drivers' bring-up took
        self.dialect = dialect
        self.mav = dialect.MAVLink(None) if dialect is not None else None
        self.messages: list = []
        self.t_us = lib.hal_time_us()
        lib.fw_init(self.t_us)
        self.period_us = lib.fw_loop_period_us()

    def step(self, seconds: float, setpoint: bool = False):
        for _ in range(int(round(seconds * 1e6 / self.period_us))):
            self.t_us += self.period_us
            self.lib.hostbus_set_time_us(self.t_us)
            if setpoint:
                self.lib.commander_link_activity(self.t_us)
                self.lib.commander_setpoint(C.byref(Setpoint(HOLD, 0, 0, 0, 0, 0)), self.t_us)
            self.lib.fw_step(self.t_us)
            # the step itself may have advanced the clock (a driver's bounded wait): keep up
            self.t_us = max(self.t_us, self.lib.hal_time_us())
        self._drain()

    def _drain(self):
        buf = C.create_string_buffer(8192)
        while True:
            n = self.lib.hostbus_serial_take(0, buf, len(buf))
            if n == 0:
                break
            if self.mav is not None:
                self.messages += self.mav.parse_buffer(buf.raw[:n]) or []

    def arm(self) -> bool:
        return self.lib.commander_arm(True, self.t_us)

    @property
    def status(self) -> VehicleStatus:
        return self.lib.vehicle_status().contents

    def texts(self) -> list[str]:
        out = []
        for m in self.messages:
            if m.get_type() == "STATUSTEXT":
                t = m.text
                out.append(t.decode(errors="replace").rstrip("\0") if isinstance(t, bytes) else t)
        return out

    def last(self, kind: str):
        return next((m for m in reversed(self.messages) if m.get_type() == kind), None)

    def imu(self) -> ImuSample | None:
        s = ImuSample()
        return s if self.lib.hal_imu_read(C.byref(s)) else None

    def altimeter(self) -> AltSample | None:
        s = AltSample()
        return s if self.lib.hal_altimeter_read(C.byref(s)) else None

    def advance(self, seconds: float):
        """Time passes for the chips without a main-loop step (driver-level tests)."""
        self.t_us += int(seconds * 1e6)
        self.lib.hostbus_set_time_us(self.t_us)


def close(a, b, tol) -> bool:
    return all(math.isclose(x, y, abs_tol=tol) for x, y in zip(a, b, strict=True))
