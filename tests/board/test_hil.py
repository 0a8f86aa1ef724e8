"""Hardware-in-the-loop (firmware/modules/hil.c, issue 8). On the host build: the first HIL_SENSOR
switches HIL on only while disarmed, samples come out exactly as sent, DISTANCE_SENSOR counts only
in HIL, and each sensor sample is answered by one HIL_ACTUATOR_CONTROLS on the port it came from.
In QEMU: the flashed image, fed by sitl's simulated airframe, holds a follower height within 10 cm
for 30 s."""

from __future__ import annotations

import ctypes as C
import os
import socket
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

import mavlink_dialect  # noqa: E402
from tests.firmware.conftest import LIB, build_firmware  # noqa: E402


class HalImu(C.Structure):
    _fields_ = [("gyro", C.c_float * 3), ("accel", C.c_float * 3), ("time_us", C.c_uint64)]


class HalAlt(C.Structure):
    _fields_ = [("range_m", C.c_float), ("time_us", C.c_uint64), ("valid", C.c_bool)]


class HilStats(C.Structure):
    _fields_ = [(n, C.c_uint32) for n in ("sensors", "ranges", "refused", "actuators")]


@pytest.fixture(scope="module")
def lib():
    build_firmware("fw-host")
    lib = C.CDLL(str(LIB))
    lib.fw_init.argtypes = lib.fw_step.argtypes = lib.host_set_time_us.argtypes = [C.c_uint64]
    lib.hil_active.restype = C.c_bool
    lib.hil_imu_read.restype = lib.hil_altimeter_read.restype = C.c_bool
    lib.hil_stats.restype = C.POINTER(HilStats)
    lib.commander_arm.argtypes = [C.c_bool, C.c_uint64]
    lib.commander_arm.restype = C.c_bool
    lib.hil_rotors_output.argtypes = [C.POINTER(C.c_float), C.c_uint64]
    lib.host_serial_inject.argtypes = [C.c_uint8, C.c_char_p, C.c_size_t]
    lib.host_serial_take.argtypes = [C.c_uint8, C.c_char_p, C.c_size_t]
    lib.host_serial_take.restype = C.c_size_t
    return lib


class Rig:
    def __init__(self, lib, armed: bool) -> None:
        self.lib, self.t = lib, 1_000_000
        self.d = mavlink_dialect.load()
        self.mav = self.d.MAVLink(None, srcSystem=255, srcComponent=190)
        lib.host_board_reset()
        lib.hil_reset()
        lib.host_set_time_us(self.t)
        lib.fw_init(self.t)
        if armed:
            assert lib.commander_arm(True, self.t)

    def send(self, msg, port: int = 1) -> None:
        data = msg.pack(self.mav)
        self.lib.host_serial_inject(port, data, len(data))
        self.t += 10_000
        self.lib.host_set_time_us(self.t)
        self.lib.fw_step(self.t)

    def sensor(self, accel=(0.1, -0.2, -9.8), gyro=(0.01, 0.02, -0.03)):
        return self.mav.hil_sensor_encode(self.t, *accel, *gyro, 0, 0, 0, 0, 0, 0, 0, 0x3F)

    def distance(self, cm: int, quality: int = 100):
        return self.mav.distance_sensor_encode(self.t // 1000, 4, 400, cm, 0, 0, 25, 0,
                                               signal_quality=quality)

    def take(self, port: int) -> list:
        buf = C.create_string_buffer(65536)
        n = self.lib.host_serial_take(port, buf, len(buf))
        return self.mav.parse_buffer(buf.raw[:n]) or []


def test_first_hil_sensor_switches_hil_on_only_when_disarmed(lib):
    cases = [
        # disarmed: HIL_SENSOR takes over the IMU
        (False, True, 1, 0),
        # armed: never switch the sensors under a flying blimp
        (True, False, 0, 1),
    ]
    for armed, active, sensors, refused in cases:
        rig = Rig(lib, armed)
        rig.send(rig.sensor())
        stats = lib.hil_stats().contents
        assert (lib.hil_active(), stats.sensors, stats.refused) == (active, sensors, refused)


def test_hil_samples_come_out_as_sent(lib):
    rig = Rig(lib, armed=False)
    cases = [
        # level and still: gravity on body -z (FRD specific force)
        ((0.0, 0.0, -9.80665), (0.0, 0.0, 0.0)),
        # every axis distinct, exactly representable in float
        ((1.5, 2.5, -3.5), (0.25, -0.5, 0.75)),
    ]
    for accel, gyro in cases:
        rig.send(rig.sensor(accel=accel, gyro=gyro))
        imu = HalImu()
        assert lib.hil_imu_read(C.byref(imu))
        assert tuple(imu.accel) == pytest.approx(accel) and tuple(imu.gyro) == pytest.approx(gyro)
        assert imu.time_us == rig.t                       # stamped with board time at arrival
        assert not lib.hil_imu_read(C.byref(imu))         # once per sample


def test_distance_sensor_counts_only_in_hil_and_flags_invalid(lib):
    rig = Rig(lib, armed=False)
    rig.send(rig.distance(120))
    assert lib.hil_stats().contents.ranges == 0          # not in HIL yet: not ours
    rig.send(rig.sensor())
    cases = [
        # a good reading: metres, valid
        (137, 100, 1.37, True),
        # signal_quality 1 means invalid (MAVLink DISTANCE_SENSOR)
        (137, 1, 1.37, False),
        # beyond max_distance (400 cm): invalid
        (500, 100, 5.0, False),
    ]
    for cm, quality, metres, valid in cases:
        rig.send(rig.distance(cm, quality))
        alt = HalAlt()
        assert lib.hil_altimeter_read(C.byref(alt))
        assert abs(alt.range_m - metres) < 1e-6 and alt.valid == valid
        assert not lib.hil_altimeter_read(C.byref(alt))   # once per new reading


def test_each_sensor_sample_gets_one_actuator_message_on_its_port(lib):
    rig = Rig(lib, armed=False)
    rig.take(1)
    rig.send(rig.sensor(), port=1)
    cmd = (C.c_float * 4)(0.5, -0.25, 1.0, 0.0)
    lib.hil_rotors_output(cmd, rig.t)
    lib.hil_rotors_output(cmd, rig.t)                     # no new sample: nothing more
    out = [m for m in rig.take(1) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(out) == 1
    assert list(out[0].controls[:4]) == [0.5, -0.25, 1.0, 0.0]
    assert out[0].mode & rig.d.MAV_MODE_FLAG_HIL_ENABLED
    assert [m for m in rig.take(0) if m.get_type() == "HIL_ACTUATOR_CONTROLS"] == []


def test_qemu_image_holds_height_within_10_cm_for_30_s_in_hil(board):
    from sitl.world import World
    from tools.flash.hil import HilBridge

    target = 1.10                      # altimeter height; the airframe starts at 0.94 m
    with World(1, seed=3, scenario="line", firmware=False, cameras=False) as world:
        bridge = HilBridge(board, world)
        bridge.run(1.0)                # sensors flowing: HIL on before arming
        bridge.arm()

        def hold(b):
            b.follower_setpoint(target)

        # climb and settle
        settled = []
        bridge.run(20.0, hold, on_tick=lambda b: settled.append(
            abs(b.altimeter_height_m() - target) < 0.05))
        assert any(settled), "never came within 5 cm of the target"
        worst = []
        bridge.run(30.0, hold, on_tick=lambda b: worst.append(
            abs(b.altimeter_height_m() - target)))
        state = bridge.latest["BLIMP_STATE"]
    assert len(worst) > 1000                       # 30 s at 50 Hz, nothing stalled
    assert max(worst) < 0.10, f"worst height error {max(worst):.3f} m"
    assert state.armed == 1 and state.mode == bridge.d.BLIMP_SETPOINT_MODE_FOLLOWER
    assert state.failsafe == 0
    assert bridge.actuator_msgs > 1000             # the rotors really came over MAVLink
    # the board's own estimate, from HIL sensors only, agrees with the truth
    assert abs(state.height_m - bridge.altimeter_height_m()) < 0.05


def test_qemu_swarm_each_blimp_on_its_own_udp_port_with_its_own_sysid(image):
    # `blimp-flash hil`: N flashed images in QEMU, each flying its airframe over HIL and
    # reached like any simulated blimp (UDP base+k), each with the SYSID preloaded in its flash
    from tools.flash.hil import run_swarm
    from tools.flash.qemu import qemu_missing_reason

    reason = qemu_missing_reason()
    if reason:
        pytest.skip(reason)
    d = mavlink_dialect.load()
    with socket.socket() as probe:          # a free UDP base (two ports above it)
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1] % 20000 + 30000
    th = threading.Thread(target=run_swarm, kwargs=dict(n=2, mavlink_base=base, duration_s=10.0),
                          daemon=True)
    th.start()
    mavs = [d.MAVLink(None, srcSystem=255, srcComponent=190) for _ in range(2)]
    for mav in mavs:
        # the bridge forwards the board's byte stream from the first datagram the ground
        # station sends, so the first datagram may begin inside a frame: skip such bytes
        mav.robust_parsing = True
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    states: dict[int, object] = {}
    deadline = time.monotonic() + 9.0
    try:
        for s in socks:
            s.settimeout(0.1)
        while time.monotonic() < deadline and len(states) < 2:
            for k, (s, mav) in enumerate(zip(socks, mavs, strict=True), 1):
                hb = mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                s.sendto(hb.pack(mav), ("127.0.0.1", base + k))
                try:
                    data, _ = s.recvfrom(65536)
                except TimeoutError:
                    continue
                for m in mav.parse_buffer(data) or []:
                    # a state whose height comes from HIL: the airframes start 0.94 m up
                    if m.get_type() == "BLIMP_STATE" and abs(m.height_m - 0.94) < 0.1:
                        states[k] = m
                        assert m.get_srcSystem() == k
    finally:
        for s in socks:
            s.close()
        th.join(timeout=15)
    assert sorted(states) == [1, 2]
