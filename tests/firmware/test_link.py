"""The firmware's MAVLink link (firmware/modules/link.c; issue 3 "Link"), unkeyed: HEARTBEAT as an
airship at 1 Hz, telemetry at the TEL_*_HZ parameter rates, COMMAND_LONG (arm, disarm, reboot, gyro
calibration, capabilities) answered with COMMAND_ACK, setpoints handed to the commander, STATUSTEXT.
pymavlink is the ground station; the whole firmware loop runs on the host board with simulated time.
"""

from __future__ import annotations

import math

import pytest

from tests.firmware import linkbus as lb


@pytest.fixture
def blimp(fwlib, dialect):
    b = lb.Blimp(lb.bind(fwlib), dialect).boot()
    b.step(0.5)
    b.recv(lb.RADIO), b.recv(lb.WIRED)
    return b


@pytest.fixture
def mav(dialect):
    return lb.gcs(dialect)


def count_over(blimp, seconds: float, port: int = lb.RADIO) -> dict[str, int]:
    """Message counts per type sent over `seconds` of simulated time (drained every 0.5 s)."""
    counts: dict[str, int] = {}
    for _ in range(round(seconds / 0.5)):
        blimp.step(0.5)
        for m in blimp.recv(port):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        blimp.take(lb.WIRED if port == lb.RADIO else lb.RADIO)
    return counts


def test_heartbeat_as_airship_at_1_hz(blimp, dialect):
    msgs = []
    for _ in range(20):
        blimp.step(0.5)
        msgs += blimp.recv()
    beats = lb.of_type(msgs, "HEARTBEAT")
    assert len(beats) == 10  # 10 s of simulated time
    states = lb.of_type(msgs, "BLIMP_STATE")
    for hb in beats:
        assert hb.type == dialect.MAV_TYPE_AIRSHIP
        assert hb.autopilot == dialect.MAV_AUTOPILOT_GENERIC
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == dialect.MAV_COMP_ID_AUTOPILOT1
    # system_status follows the failsafe flags of the state message sent just before it
    last = states[-1]
    expected = dialect.MAV_STATE_CRITICAL if last.failsafe else dialect.MAV_STATE_ACTIVE
    assert beats[-1].system_status == expected
    assert bool(beats[-1].base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED) == bool(last.armed)


def test_heartbeat_on_both_ports(blimp):
    blimp.step(2.0)
    assert len(lb.of_type(blimp.recv(lb.RADIO), "HEARTBEAT")) == 2
    assert len(lb.of_type(blimp.recv(lb.WIRED), "HEARTBEAT")) == 2


RATES = [
    # (case, parameter, rate [Hz], message, count expected in 10 s)
    ("state_default", "TEL_STATE_HZ", 20.0, "BLIMP_STATE", 200),
    ("state_slow", "TEL_STATE_HZ", 5.0, "BLIMP_STATE", 50),
    ("state_off", "TEL_STATE_HZ", 0.0, "BLIMP_STATE", 0),  # 0 disables
    ("attitude_default", "TEL_ATT_HZ", 10.0, "ATTITUDE", 100),
    ("attitude_fast", "TEL_ATT_HZ", 25.0, "ATTITUDE", 250),
    ("distance_default", "TEL_DIST_HZ", 5.0, "DISTANCE_SENSOR", 50),
    ("distance_off", "TEL_DIST_HZ", 0.0, "DISTANCE_SENSOR", 0),
    ("sys_default", "TEL_SYS_HZ", 1.0, "SYS_STATUS", 10),
    ("sys_fast", "TEL_SYS_HZ", 4.0, "SYS_STATUS", 40),
]


@pytest.mark.parametrize("case,param,hz,msg,expected", RATES, ids=[r[0] for r in RATES])
def test_telemetry_rate_follows_parameter(blimp, mav, case, param, hz, msg, expected):
    # set through the parameter protocol, as the ground station would
    blimp.send(lb.param_set(mav, param, hz, 9))
    blimp.step(0.5)
    blimp.recv(), blimp.take(lb.WIRED)
    assert count_over(blimp, 10.0).get(msg, 0) == expected


def test_telemetry_content_is_the_vehicle_state(blimp, dialect):
    blimp.step(1.0)
    msgs = blimp.recv()
    state = lb.of_type(msgs, "BLIMP_STATE")[-1]
    att = lb.of_type(msgs, "ATTITUDE")[-1]
    sys_status = lb.of_type(msgs, "SYS_STATUS")[-1]
    dist = lb.of_type(msgs, "DISTANCE_SENSOR")[-1]
    assert state.loop_rate_hz == blimp.lib.param_get_i(blimp.param_id("LOOP_RATE_HZ"))
    assert att.roll == state.roll_rad and att.pitch == state.pitch_rad
    assert dist.orientation == dialect.MAV_SENSOR_ROTATION_PITCH_270
    assert dist.type == dialect.MAV_DISTANCE_SENSOR_LASER
    lo = blimp.lib.param_get(blimp.param_id("ALT_RNG_MIN"))
    hi = blimp.lib.param_get(blimp.param_id("ALT_RNG_MAX"))
    assert (dist.min_distance, dist.max_distance) == (round(lo * 100), round(hi * 100))
    assert sys_status.onboard_control_sensors_present & dialect.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert 0 <= state.time_boot_ms <= blimp.now_us // 1000


def ack_of(blimp, cmd: int) -> list:
    return [m for m in lb.of_type(blimp.recv(), "COMMAND_ACK") if m.command == cmd]


def last_state(blimp):
    blimp.step(0.2)
    return lb.of_type(blimp.recv(), "BLIMP_STATE")[-1]


def test_arm_and_disarm_are_acked_and_applied(blimp, mav, dialect):
    arm = dialect.MAV_CMD_COMPONENT_ARM_DISARM
    blimp.send(lb.command(dialect, mav, arm, 1.0))
    acks = ack_of(blimp, arm)
    assert [a.result for a in acks] == [dialect.MAV_RESULT_ACCEPTED]
    assert (acks[0].target_system, acks[0].target_component) == (lb.GCS_SYSID, lb.GCS_COMPID)
    assert last_state(blimp).armed == 1
    blimp.send(lb.command(dialect, mav, arm, 0.0))
    assert [a.result for a in ack_of(blimp, arm)] == [dialect.MAV_RESULT_ACCEPTED]
    assert last_state(blimp).armed == 0


COMMANDS = [
    # (case, command name, param1, params 3..7, expected result)
    ("arm_nan", "MAV_CMD_COMPONENT_ARM_DISARM", math.nan, (0, 0, 0, 0, 0), "DENIED"),  # NaN: no
    ("arm_two", "MAV_CMD_COMPONENT_ARM_DISARM", 2.0, (0, 0, 0, 0, 0), "DENIED"),  # not 0/1
    ("gyro_cal", "MAV_CMD_PREFLIGHT_CALIBRATION", 1.0, (0, 0, 0, 0, 0), "ACCEPTED"),  # disarmed
    (
        "accel_cal",
        "MAV_CMD_PREFLIGHT_CALIBRATION",
        0.0,
        (0, 0, 1, 0, 0),
        "UNSUPPORTED",
    ),  # gyro only
    ("reboot", "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN", 1.0, (0, 0, 0, 0, 0), "ACCEPTED"),
    ("shutdown", "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN", 2.0, (0, 0, 0, 0, 0), "UNSUPPORTED"),
    ("takeoff", "MAV_CMD_NAV_TAKEOFF", 0.0, (0, 0, 0, 0, 0), "UNSUPPORTED"),  # not a blimp's
    ("capabilities", "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES", 1.0, (0, 0, 0, 0, 0), "ACCEPTED"),
]


@pytest.mark.parametrize("case,name,p1,rest,result", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_command_is_acked(blimp, mav, dialect, case, name, p1, rest, result):
    cmd = getattr(dialect, name)
    blimp.send(lb.command(dialect, mav, cmd, p1, params=rest))
    acks = ack_of(blimp, cmd)
    assert [a.result for a in acks] == [getattr(dialect, f"MAV_RESULT_{result}")]


def test_reboot_comes_after_the_ack(blimp, mav, dialect):
    cmd = dialect.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
    before = blimp.lib.host_reboot_requests()
    blimp.send(lb.command(dialect, mav, cmd, 1.0))
    assert [a.result for a in ack_of(blimp, cmd)] == [dialect.MAV_RESULT_ACCEPTED]
    assert blimp.lib.host_reboot_requests() == before  # the ACK is out first
    blimp.step(0.2)
    assert blimp.lib.host_reboot_requests() == before + 1


def test_reboot_refused_while_armed(blimp, mav, dialect):
    blimp.send(lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=3)
    cmd = dialect.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
    before = blimp.lib.host_reboot_requests()
    blimp.send(lb.command(dialect, mav, cmd, 1.0))
    assert [a.result for a in ack_of(blimp, cmd)] == [dialect.MAV_RESULT_DENIED]
    blimp.step(0.5)
    assert blimp.lib.host_reboot_requests() == before


def test_calibration_refused_while_armed_and_arming_refused_while_calibrating(blimp, mav, dialect):
    arm, cal = dialect.MAV_CMD_COMPONENT_ARM_DISARM, dialect.MAV_CMD_PREFLIGHT_CALIBRATION
    blimp.send(lb.command(dialect, mav, cal, 1.0))
    assert [a.result for a in ack_of(blimp, cal)] == [dialect.MAV_RESULT_ACCEPTED]
    blimp.send(lb.command(dialect, mav, arm, 1.0))  # calibration in progress
    assert [a.result for a in ack_of(blimp, arm)] == [dialect.MAV_RESULT_DENIED]
    blimp.boot()
    blimp.send(lb.command(dialect, mav, arm, 1.0), steps=3)
    blimp.recv()
    blimp.send(lb.command(dialect, mav, cal, 1.0))
    assert [a.result for a in ack_of(blimp, cal)] == [dialect.MAV_RESULT_DENIED]


REQUESTS = [
    # (case, command, param1) each answered by ACK then AUTOPILOT_VERSION
    ("request_message", "MAV_CMD_REQUEST_MESSAGE", "MAVLINK_MSG_ID_AUTOPILOT_VERSION"),
    ("capabilities", "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES", None),
]


@pytest.mark.parametrize("case,name,p1", REQUESTS, ids=[r[0] for r in REQUESTS])
def test_autopilot_version_on_request(blimp, mav, dialect, case, name, p1):
    cmd = getattr(dialect, name)
    blimp.send(lb.command(dialect, mav, cmd, float(getattr(dialect, p1)) if p1 else 1.0))
    msgs = blimp.recv()
    kinds = [m.get_type() for m in msgs if m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION")]
    assert kinds == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    version = lb.of_type(msgs, "AUTOPILOT_VERSION")[0]
    # parameters go as REAL32 only: neither encoding bit (QGC would decode C-cast or bytewise)
    assert not version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_request_message_for_unknown_id_is_denied(blimp, mav, dialect):
    cmd = dialect.MAV_CMD_REQUEST_MESSAGE
    blimp.send(lb.command(dialect, mav, cmd, 12345.0))
    assert [a.result for a in ack_of(blimp, cmd)] == [dialect.MAV_RESULT_DENIED]


def test_command_for_another_blimp_is_ignored(blimp, mav, dialect):
    blimp.send(
        lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=7), steps=30
    )
    msgs = blimp.recv()
    assert lb.of_type(msgs, "COMMAND_ACK") == []
    assert lb.of_type(msgs, "BLIMP_STATE")[-1].armed == 0
    assert blimp.stats().commands == 0


SETPOINTS = [
    # (case, setpoint fields, applied?)
    ("valid_operator", dict(force_x_n=0.1), True),
    ("nan_force", dict(force_x_n=math.nan), False),  # NaN never applied
    ("inf_torque", dict(torque_z_nm=math.inf), False),  # nor Inf
    ("force_over_limit", dict(force_x_n=1e3), False),  # beyond SP_FORCE_MAX
    ("unknown_mode", dict(mode=9), False),  # not a BLIMP_SETPOINT_MODE
    ("other_blimp", dict(target=7, force_x_n=0.1), None),  # not for us: neither
]


@pytest.mark.parametrize("case,fields,applied", SETPOINTS, ids=[s[0] for s in SETPOINTS])
def test_setpoint_reaches_commander(blimp, mav, dialect, case, fields, applied):
    arm = dialect.MAV_CMD_COMPONENT_ARM_DISARM
    blimp.send(lb.command(dialect, mav, arm, 1.0), steps=2)
    before_rejected = last_state(blimp).setpoints_rejected
    before_count = blimp.stats().setpoints
    blimp.send(lb.setpoint(dialect, mav, **fields), steps=2)
    state = last_state(blimp)
    if applied is None:
        assert blimp.stats().setpoints == before_count
        assert state.setpoints_rejected == before_rejected
        assert state.mode == dialect.BLIMP_SETPOINT_MODE_HOLD
    elif applied:
        assert state.setpoints_rejected == before_rejected
        assert state.mode == dialect.BLIMP_SETPOINT_MODE_OPERATOR
    else:
        assert state.setpoints_rejected == before_rejected + 1
        assert state.mode == dialect.BLIMP_SETPOINT_MODE_HOLD


def test_statustext_goes_out_on_both_ports(blimp):
    blimp.lib.link_statustext(4, b"failsafe on: test text that is longer than fifty characters!")
    for port in (lb.RADIO, lb.WIRED):
        msgs = lb.of_type(blimp.recv(port), "STATUSTEXT")
        assert [(m.severity, m.text) for m in msgs] == [
            (4, "failsafe on: test text that is longer than fifty c")
        ]


def test_bad_crc_is_counted_not_obeyed(blimp, mav, dialect):
    frame = bytearray(lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    frame[-1] ^= 0xFF
    before = blimp.stats().rx_bad_crc
    blimp.send(bytes(frame), steps=2)
    assert blimp.stats().rx_bad_crc == before + 1
    assert lb.of_type(blimp.recv(), "COMMAND_ACK") == []


def test_bad_frames_show_in_sys_status(blimp, mav, dialect):
    good = lb.command(dialect, mav, dialect.MAV_CMD_REQUEST_MESSAGE, 0.0)
    bad = bytearray(good)
    bad[-2] ^= 0x55
    blimp.send([bytes(bad)] * 4 + [good], steps=2)
    blimp.step(1.0)
    status = lb.of_type(blimp.recv(), "SYS_STATUS")[-1]
    assert status.errors_count1 == 4  # bad CRC
    assert status.errors_comm == 4


def test_wired_port_streams_telemetry_only_while_someone_talks(blimp, mav, dialect):
    """Heartbeats always go out on the wired port; the telemetry streams only after it hears a
    frame, and stop 5 s after the last one (each signed frame costs the loop a SHA-256)."""
    blimp.step(2.0)
    idle = {m.get_type() for m in blimp.recv(lb.WIRED)}
    assert idle == {"HEARTBEAT"}
    blimp.send(lb.heartbeat(dialect, mav), port=lb.WIRED)
    blimp.step(2.0)
    talking = {m.get_type() for m in blimp.recv(lb.WIRED)}
    assert {"HEARTBEAT", "BLIMP_STATE", "ATTITUDE", "SYS_STATUS"} <= talking
    blimp.step(4.0)
    blimp.recv(lb.WIRED)
    blimp.step(2.0)
    assert {m.get_type() for m in blimp.recv(lb.WIRED)} == {"HEARTBEAT"}


def test_heartbeat_is_critical_and_armed_in_failsafe(blimp, mav, dialect):
    """Armed with no setpoint: the setpoint-timeout failsafe raises, the heartbeat says CRITICAL."""
    blimp.send(lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    timeout = blimp.lib.param_get(blimp.param_id("FS_SP_TIMEOUT"))
    blimp.step(timeout + 1.5)
    msgs = blimp.recv()
    assert lb.of_type(msgs, "BLIMP_STATE")[-1].failsafe & dialect.BLIMP_FAILSAFE_SETPOINT_TIMEOUT
    beat = lb.of_type(msgs, "HEARTBEAT")[-1]
    assert beat.system_status == dialect.MAV_STATE_CRITICAL
    assert beat.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert any("failsafe on" in t for t in lb.texts(msgs))


def test_rx_idle_only_between_frames(blimp, mav, dialect):
    """link_rx_idle (the fuzz harnesses ask it before a frame that must be read whole): the port's
    parser is between frames after boot, after bytes that start no frame and after a whole frame,
    not after part of one; the other port is not affected; a port that does not exist is never idle.
    """
    frame = lb.heartbeat(dialect, mav)
    assert blimp.lib.link_rx_idle(lb.RADIO) and blimp.lib.link_rx_idle(lb.WIRED)
    blimp.send(b"\x00\x55")  # no start byte: still between frames
    assert blimp.lib.link_rx_idle(lb.RADIO)
    blimp.send(frame[:5])
    assert not blimp.lib.link_rx_idle(lb.RADIO)
    assert blimp.lib.link_rx_idle(lb.WIRED)
    blimp.send(frame[5:])
    assert blimp.lib.link_rx_idle(lb.RADIO)
    assert not blimp.lib.link_rx_idle(2)
