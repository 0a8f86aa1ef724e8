"""A general ground station against a keyed blimp (issue 20): pymavlink replays QGroundControl's
connect sequence, signed, over the radio port of the host build: AUTOPILOT_VERSION (ASCII custom
version), PROTOCOL_VERSION (MAVLink 2), AVAILABLE_MODES by name, every parameter at its true
value (integers too) and an integer write that round-trips, MISSION_COUNT 0, BATTERY_STATUS and
ALTITUDE streaming with the heartbeat, CURRENT_MODE, and a mode change that works signed and is
refused unsigned (ERROR STATUSTEXT naming signing). QGroundControl itself was not run."""

from __future__ import annotations

import pytest

from tests.firmware import linkbus as lb
from tests.firmware import test_link_signing, test_params_mavlink

# the fixtures of a keyed host-build blimp and its signed ground station, and the parameter table
blimp, gs, signed = test_link_signing.blimp, test_link_signing.gs, test_link_signing.signed
table = test_params_mavlink.table


def ask(blimp, gs, build, seconds: float = 0.1) -> list:
    blimp.send(signed(blimp, gs, build))
    blimp.step(seconds)
    return blimp.recv()


def request(dialect, msgid: int, p2: float = 0.0):
    return lambda m: lb.command(dialect, m, dialect.MAV_CMD_REQUEST_MESSAGE, float(msgid), p2)


def acks(msgs, cmd) -> list[int]:
    return [a.result for a in lb.of_type(msgs, "COMMAND_ACK") if a.command == cmd]


def test_qgc_connect_sequence(blimp, gs, dialect, table):  # noqa: F811
    d = dialect
    # 1. AUTOPILOT_VERSION: MAVLink 2, no parameter-encoding bit, custom version in ASCII
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    (v,) = lb.of_type(msgs, "AUTOPILOT_VERSION")
    assert v.capabilities & d.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert bytes(v.flight_custom_version).decode("ascii").isalnum()
    # 2. PROTOCOL_VERSION: answered, not DENIED (else QGC falls back to MAVLink 1: unsigned)
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_PROTOCOL_VERSION))
    assert acks(msgs, d.MAV_CMD_REQUEST_MESSAGE) == [d.MAV_RESULT_ACCEPTED]
    (pv,) = lb.of_type(msgs, "PROTOCOL_VERSION")
    assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
    # 3. standard modes: all of them (param2 = 0), by name, custom_mode = BLIMP_SETPOINT_MODE
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_AVAILABLE_MODES, 0.0))
    modes = lb.of_type(msgs, "AVAILABLE_MODES")
    assert [(m.mode_index, m.number_modes, m.mode_name, m.custom_mode) for m in modes] == [
        (1, 3, "HOLD", d.BLIMP_SETPOINT_MODE_HOLD),
        (2, 3, "OPERATOR", d.BLIMP_SETPOINT_MODE_OPERATOR),
        (3, 3, "FOLLOWER", d.BLIMP_SETPOINT_MODE_FOLLOWER)]
    assert modes[0].standard_mode == d.MAV_STANDARD_MODE_ALTITUDE_HOLD
    assert [m.standard_mode for m in modes[1:]] == [d.MAV_STANDARD_MODE_NON_STANDARD] * 2
    # one mode by its index
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_AVAILABLE_MODES, 3.0))
    assert [m.mode_name for m in lb.of_type(msgs, "AVAILABLE_MODES")] == ["FOLLOWER"]
    # 4. parameters: every one at its true value, however it is typed in params.toml
    blimp.send(signed(blimp, gs, lambda m: m.param_request_list_encode(1, 1).pack(m)))
    blimp.step(len(table) * 0.02 + 0.5)
    got = {m.param_id: m for m in lb.of_type(blimp.recv(), "PARAM_VALUE")}
    assert set(got) == {p["name"] for p in table}
    for p in table:
        assert got[p["name"]].param_type == d.MAV_PARAM_TYPE_REAL32
        assert got[p["name"]].param_value == pytest.approx(p["default"], rel=1e-6, abs=1e-9)
    # an integer write round-trips (QGC writes what it read: REAL32)
    p = next(p for p in table if p["name"] == "LOOP_RATE_HZ")
    new = float(p["default"]) + 10.0
    msgs = ask(blimp, gs, lambda m: lb.param_set(m, "LOOP_RATE_HZ", new, d.MAV_PARAM_TYPE_REAL32))
    assert [m.param_value for m in lb.of_type(msgs, "PARAM_VALUE")] == [new]
    msgs = ask(blimp, gs, lambda m: m.param_request_read_encode(1, 1, b"LOOP_RATE_HZ", -1).pack(m))
    assert [m.param_value for m in lb.of_type(msgs, "PARAM_VALUE")] == [new]
    # 5. missions: none, of any type, so QGC's transfer ends
    for mtype in (d.MAV_MISSION_TYPE_MISSION, d.MAV_MISSION_TYPE_FENCE, d.MAV_MISSION_TYPE_RALLY):
        msgs = ask(blimp, gs, lambda m, t=mtype: m.mission_request_list_encode(1, 1, t).pack(m))
        (c,) = lb.of_type(msgs, "MISSION_COUNT")
        assert (c.count, c.mission_type, c.target_system) == (0, mtype, lb.GCS_SYSID)
    # 6. streams with every heartbeat: battery and altitude; the current mode with every
    # second one (the mode did not change here)
    blimp.step(4.0)
    msgs = blimp.recv()
    beats = len(lb.of_type(msgs, "HEARTBEAT"))
    assert beats >= 4
    for name in ("BATTERY_STATUS", "ALTITUDE"):
        assert len(lb.of_type(msgs, name)) == beats, name
    assert len(lb.of_type(msgs, "CURRENT_MODE")) in (beats // 2, (beats + 1) // 2)
    bat = lb.of_type(msgs, "BATTERY_STATUS")[-1]
    sys_status = lb.of_type(msgs, "SYS_STATUS")[-1]
    assert bat.voltages[0] == sys_status.voltage_battery
    alt = lb.of_type(msgs, "ALTITUDE")[-1]
    state = lb.of_type(msgs, "BLIMP_STATE")[-1]
    assert alt.altitude_relative == pytest.approx(state.height_m, abs=0.05)
    cm = lb.of_type(msgs, "CURRENT_MODE")[-1]
    assert cm.custom_mode == lb.of_type(msgs, "HEARTBEAT")[-1].custom_mode == state.mode


def arm(blimp, gs, dialect):
    msgs = ask(blimp, gs,
               lambda m: lb.command(dialect, m, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert acks(msgs, dialect.MAV_CMD_COMPONENT_ARM_DISARM) == [dialect.MAV_RESULT_ACCEPTED]


def mode_in_force(blimp) -> int:
    blimp.step(1.1)
    msgs = blimp.recv()
    hb = lb.of_type(msgs, "HEARTBEAT")[-1]
    assert hb.base_mode & 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert lb.of_type(msgs, "BLIMP_STATE")[-1].mode == hb.custom_mode
    return hb.custom_mode


SET_HOLD = [
    # (case, command, param1, param2)
    ("standard_mode", "MAV_CMD_DO_SET_STANDARD_MODE", "MAV_STANDARD_MODE_ALTITUDE_HOLD", 0.0),
    ("set_mode", "MAV_CMD_DO_SET_MODE", "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED", 0.0),
]


@pytest.mark.parametrize("case,cmd,p1,p2", SET_HOLD, ids=[c[0] for c in SET_HOLD])
def test_hold_by_command_signed_and_refused_unsigned(blimp, gs, dialect, case, cmd, p1, p2):
    d = dialect
    cmd, p1 = getattr(d, cmd), float(getattr(d, p1))
    arm(blimp, gs, d)
    # the stream flies OPERATOR; then the stream stops, as when another station takes over
    blimp.send(signed(blimp, gs, lambda m: lb.setpoint(d, m, mode=d.BLIMP_SETPOINT_MODE_OPERATOR)))
    blimp.step(0.2)
    blimp.recv()
    assert blimp.lib.commander_requested_mode() == d.BLIMP_SETPOINT_MODE_OPERATOR
    # unsigned: not obeyed, no ACK, and an ERROR STATUSTEXT that names signing
    plain = lb.gcs(d)
    blimp.send(lb.command(d, plain, cmd, p1, p2))
    blimp.step(0.1)
    msgs = blimp.recv()
    assert acks(msgs, cmd) == []
    refusals = [t for t in lb.of_type(msgs, "STATUSTEXT") if "sign" in t.text]
    assert [t.severity for t in refusals] == [d.MAV_SEVERITY_ERROR]
    assert blimp.lib.commander_requested_mode() == d.BLIMP_SETPOINT_MODE_OPERATOR
    # signed: HOLD at once
    msgs = ask(blimp, gs, lambda m: lb.command(d, m, cmd, p1, p2))
    assert acks(msgs, cmd) == [d.MAV_RESULT_ACCEPTED]
    assert blimp.lib.commander_requested_mode() == d.BLIMP_SETPOINT_MODE_HOLD
    assert mode_in_force(blimp) == d.BLIMP_SETPOINT_MODE_HOLD


REFUSED = [
    # (case, command, param1, param2, result): stream modes cannot be set by a command
    ("operator_by_set_mode", "MAV_CMD_DO_SET_MODE", 1.0, 1.0, "MAV_RESULT_DENIED"),
    ("follower_by_set_mode", "MAV_CMD_DO_SET_MODE", 1.0, 2.0, "MAV_RESULT_DENIED"),
    ("unknown_custom_mode", "MAV_CMD_DO_SET_MODE", 1.0, 7.0, "MAV_RESULT_FAILED"),
    ("no_custom_flag", "MAV_CMD_DO_SET_MODE", 0.0, 0.0, "MAV_RESULT_DENIED"),
    # a base mode that is no byte of flags (the fuzzers' finds: a cast of it was undefined)
    ("negative_base_mode", "MAV_CMD_DO_SET_MODE", -7.78, 0.0, "MAV_RESULT_DENIED"),
    ("infinite_base_mode", "MAV_CMD_DO_SET_MODE", float("-inf"), 0.0, "MAV_RESULT_DENIED"),
    ("nan_base_mode", "MAV_CMD_DO_SET_MODE", float("nan"), 0.0, "MAV_RESULT_DENIED"),
    ("fractional_base_mode", "MAV_CMD_DO_SET_MODE", 1.5, 0.0, "MAV_RESULT_DENIED"),
    ("standard_position_hold", "MAV_CMD_DO_SET_STANDARD_MODE", 1.0, 0.0, "MAV_RESULT_FAILED"),
]


@pytest.mark.parametrize("case,cmd,p1,p2,result", REFUSED, ids=[c[0] for c in REFUSED])
def test_stream_modes_are_not_set_by_command(blimp, gs, dialect, case, cmd, p1, p2, result):
    d = dialect
    cmd = getattr(d, cmd)
    arm(blimp, gs, d)
    msgs = ask(blimp, gs, lambda m: lb.command(d, m, cmd, p1, p2))
    assert acks(msgs, cmd) == [getattr(d, result)]
    assert mode_in_force(blimp) == d.BLIMP_SETPOINT_MODE_HOLD  # armed: HOLD until a setpoint


def test_current_mode_reports_the_stream_mode_and_the_failsafe_hold(blimp, gs, dialect):
    d = dialect
    arm(blimp, gs, d)
    blimp.send(signed(blimp, gs, lambda m: lb.setpoint(d, m, mode=d.BLIMP_SETPOINT_MODE_FOLLOWER)))
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_CURRENT_MODE))
    cm = lb.of_type(msgs, "CURRENT_MODE")[-1]  # (a heartbeat may bring one too)
    assert (cm.custom_mode, cm.intended_custom_mode) == (d.BLIMP_SETPOINT_MODE_FOLLOWER,) * 2
    # no more setpoints: the setpoint-timeout failsafe holds; the intended mode is still FOLLOWER
    blimp.step(1.5)
    blimp.recv()
    msgs = ask(blimp, gs, request(d, d.MAVLINK_MSG_ID_CURRENT_MODE))
    cm = lb.of_type(msgs, "CURRENT_MODE")[-1]  # (a heartbeat may bring one too)
    assert (cm.custom_mode, cm.intended_custom_mode) == (d.BLIMP_SETPOINT_MODE_HOLD,
                                                         d.BLIMP_SETPOINT_MODE_FOLLOWER)
    assert cm.standard_mode == d.MAV_STANDARD_MODE_ALTITUDE_HOLD


def test_a_mode_change_is_reported_with_the_next_heartbeat(blimp, gs, dialect):
    # CURRENT_MODE streams with every second heartbeat, and with the first one after a change:
    # two changes one heartbeat apart are both reported, whatever the stream's phase
    d = dialect
    arm(blimp, gs, d)
    blimp.step(2.5)
    blimp.recv()
    for mode in (d.BLIMP_SETPOINT_MODE_FOLLOWER, d.BLIMP_SETPOINT_MODE_OPERATOR):
        seen: list = []
        for _ in range(40):  # setpoints of this mode at 20 Hz until a heartbeat has gone out
            blimp.send(signed(blimp, gs, lambda m, mode=mode: lb.setpoint(d, m, mode=mode)))
            blimp.step(0.05)
            seen += blimp.recv()
            if lb.of_type(seen, "HEARTBEAT"):
                break
        beat = next(k for k, m in enumerate(seen) if m.get_type() == "HEARTBEAT")
        assert seen[beat].custom_mode == mode
        with_it = [m for m in seen[beat:] if m.get_type() == "CURRENT_MODE"]
        assert [m.custom_mode for m in with_it] == [mode]
