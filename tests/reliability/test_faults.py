"""Fault injection in SITL (issue 10), each with its expected outcome: the ground station killed
mid-flight (hold on FS_SP_TIMEOUT, descend on FS_LINK_TIMEOUT, disarm near the floor); NaN,
huge, out-of-range and stale setpoints (refused and counted in BLIMP_STATE.setpoints_rejected;
the blimp flies its last valid one or holds); a parameter flood; a stuck altimeter. The real
firmware in the simulator's World, in lockstep; pymavlink is the attacker. Times are simulated.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import mavlink_dialect
from sitl.world import World
from tests.sitl.conftest import GroundStation as Pymav
from tests.sitl.conftest import altimeter_height_m, fly, wait_until_armed

from .conftest import lockstep_gs, needs_firmware

pytestmark = needs_firmware
D = mavlink_dialect.load()
SP_TIMEOUT_S, LINK_TIMEOUT_S, LAND_M, DESCENT_MAX_S = 1.0, 5.0, 0.15, 30.0  # params.toml


def watch(world, seconds: float, step_s: float = 0.05, until=None) -> list[dict]:
    """Read every blimp's radio with pymavlink while nobody sends: per BLIMP_STATE, its time
    [s], sysid, fields and the ground-truth altimeter height."""
    parsers = {k: D.MAVLink(None) for k in world.sysids}
    out: list[dict] = []
    end = world.time_us + int(seconds * 1e6)
    while world.time_us < end:
        world.run_until(world.time_us + int(step_s * 1e6))
        truth = altimeter_height_m(world)
        for k, mav in parsers.items():
            for m in mav.parse_buffer(world.link(k).read()) or []:
                if m.get_type() == "BLIMP_STATE":
                    out.append({"t": world.time_us * 1e-6, "sysid": k, "fs": m.failsafe,
                                "mode": m.mode, "armed": m.armed, "truth_m": truth[k - 1]})
        if until is not None and until(out):
            break
    return out


def first(rows, pred) -> float:
    return next(r["t"] for r in rows if pred(r))


def test_ground_station_killed_mid_flight_hold_then_descend_and_disarm():
    with World(2, seed=7, scenario="line", cameras=False, radio="ideal") as world:
        session, taps = lockstep_gs(world, 2)
        session.run(8.0)
        assert all(t.latest["BLIMP_STATE"].armed == 1 for t in taps.values())
        killed = world.time_us * 1e-6      # from here on the ground station sends nothing
        h0 = altimeter_height_m(world).copy()
        rows = watch(world, LINK_TIMEOUT_S + DESCENT_MAX_S + 2.0,
                     until=lambda r: sum(1 for x in r[-4:] if x["armed"] == 0) >= 4)
    for k in (1, 2):
        mine = [r for r in rows if r["sysid"] == k]
        t_hold = first(mine, lambda r: r["fs"] & D.BLIMP_FAILSAFE_SETPOINT_TIMEOUT) - killed
        t_lost = first(mine, lambda r: r["fs"] & D.BLIMP_FAILSAFE_LINK_LOST) - killed
        t_off = first(mine, lambda r: r["armed"] == 0) - killed
        # expected: HOLD after FS_SP_TIMEOUT, DESCEND after FS_LINK_TIMEOUT, then disarm
        assert SP_TIMEOUT_S <= t_hold <= SP_TIMEOUT_S + 0.2, t_hold
        assert LINK_TIMEOUT_S <= t_lost <= LINK_TIMEOUT_S + 0.2, t_lost
        assert t_lost < t_off <= LINK_TIMEOUT_S + DESCENT_MAX_S + 0.2, t_off
        holding = [r for r in mine if killed + t_hold + 0.2 < r["t"] < killed + t_lost]
        assert holding and all(r["mode"] == D.BLIMP_SETPOINT_MODE_HOLD for r in holding)
        assert max(abs(r["truth_m"] - h0[k - 1]) for r in holding) < 0.15   # it held height
        at_lost = next(r["truth_m"] for r in mine if r["t"] >= killed + t_lost)
        at_off = next(r["truth_m"] for r in mine if r["armed"] == 0)
        assert at_off < at_lost - 0.3 and at_off < LAND_M + 0.15     # it came down, then off
        print(f"blimp {k}: h={h0[k - 1]:.2f} m, HOLD at +{t_hold:.2f} s, LINK_LOST at "
              f"+{t_lost:.2f} s (h={at_lost:.2f} m), disarmed at +{t_off:.2f} s "
              f"(h={at_off:.2f} m)")


H0 = 1.0
RANGES = {p["name"]: (p["min"], p["max"]) for p in tomllib.loads(
    (Path(__file__).resolve().parents[2] / "firmware/params.toml").read_text())["param"]}


def follower(height_m=H0, mode=None, pitch_rad=0.0):
    def send(gs):
        gs.seq = (gs.seq + 1) & 0xFFFF
        gs.mav.blimp_setpoint_send(gs.world.time_us // 1000 & 0xFFFFFFFF, gs.sysid, 1,
                                   D.BLIMP_SETPOINT_MODE_FOLLOWER if mode is None else mode,
                                   0.0, 0.0, 0.0, pitch_rad, height_m, gs.seq)
    return send


def operator(force_x_n=0.0, force_z_n=0.0, torque_z_nm=0.0):
    def send(gs):
        gs.mav.blimp_setpoint_send(0, gs.sysid, 1, D.BLIMP_SETPOINT_MODE_OPERATOR, force_x_n,
                                   force_z_n, torque_z_nm, 0.0, 0.0, 0)
    return send


BAD = [
    # (case, bad setpoint, also keep sending the valid one, expected mode afterwards)
    ("nan_height", follower(height_m=math.nan), False, "HOLD"),
    ("inf_force", operator(force_x_n=math.inf), False, "HOLD"),
    ("huge_force", operator(force_x_n=1e6), False, "HOLD"),          # a full-thrust lunge
    ("huge_torque", operator(torque_z_nm=-1e9), False, "HOLD"),
    ("height_out_of_room", follower(height_m=1e4), False, "HOLD"),
    ("negative_height", follower(height_m=-1.0), False, "HOLD"),
    ("unknown_mode", follower(mode=77), False, "HOLD"),
    ("nan_pitch", follower(pitch_rad=math.nan), False, "HOLD"),
    # bad ones between valid ones: the valid one keeps being flown
    ("nan_between_valid", follower(height_m=math.nan), True, "FOLLOWER"),
    ("huge_between_valid", operator(force_z_n=-1e6), True, "FOLLOWER"),
    # stale: the stream simply stops (heartbeats go on): the old setpoint is not flown forever
    ("stale", None, False, "HOLD"),
]


@pytest.mark.parametrize("case,bad,keep_valid,mode", BAD, ids=[b[0] for b in BAD])
def test_bad_setpoints_are_refused_counted_and_flown_safely(case, bad, keep_valid, mode):
    with World(1, seed=11, scenario="line", cameras=False, radio="ideal") as world:
        gs = Pymav(world, 1)
        wait_until_armed(world, gs)
        valid = follower()
        fly(world, [gs], 8.0, valid)                      # settle at H0 on valid setpoints
        before = gs.latest["BLIMP_STATE"]
        p0 = world.af.p[0].copy()
        sent = [0]

        def attack(g):
            if keep_valid:
                valid(g)
            if bad is not None:
                bad(g)
                sent[0] += 1

        heights = []
        for _ in range(40):                               # 4 s of 20 Hz bad setpoints
            fly(world, [gs], 0.1, attack)
            heights.append(altimeter_height_m(world)[0])
        fly(world, [gs], 0.2, valid if keep_valid else None)   # let the last state arrive
        after = gs.latest["BLIMP_STATE"]
        rejected = after.setpoints_rejected - before.setpoints_rejected
        assert rejected == sent[0]                        # every bad one refused and counted
        assert after.armed == 1
        assert after.mode == getattr(D, f"BLIMP_SETPOINT_MODE_{mode}")
        assert max(abs(h - H0) for h in heights) < 0.15   # never flew the bad value
        assert np.linalg.norm(world.af.p[0, :2] - p0[:2]) < 0.3
        assert np.isfinite(world.af.p).all()
        print(f"{case}: sent {sent[0]}, rejected {rejected}, mode {mode}, "
              f"height {min(heights):.3f}..{max(heights):.3f} m")


def param_table(world, gs, seconds: float = 3.0) -> dict[str, float]:
    """Every parameter as the blimp reports it (PARAM_REQUEST_LIST, then PARAM_VALUEs)."""
    got: dict[str, float] = {}
    original_pump = gs.pump

    def pump():
        for msg in gs.mav.parse_buffer(gs.pipe.read()) or []:
            gs.latest[msg.get_type()] = msg
            gs.counts[msg.get_type()] = gs.counts.get(msg.get_type(), 0) + 1
            if msg.get_type() == "PARAM_VALUE":
                got[msg.param_id] = msg.param_value
    gs.pump = pump
    gs.mav.param_request_list_send(gs.sysid, 1)
    fly(world, [gs], seconds, follower())
    gs.pump = original_pump
    return got


def flood(world, gs, names, seconds: float, per_tick: int) -> int:
    """Each 10 ms: per_tick PARAM_SETs with values no parameter takes (NaN, +-inf, 1e30,
    unknown names) and one PARAM_REQUEST_LIST, beside the normal 20 Hz setpoint. Returns
    how many flood messages were sent."""
    bad_values = [math.nan, math.inf, -math.inf, 1e30, -1e30]
    sent = 0
    for i in range(int(seconds * 100)):
        for j in range(per_tick):
            name = names[(i * per_tick + j) % len(names)] if j % 4 else f"NO_SUCH_{j}"
            gs.mav.param_set_send(gs.sysid, 1, name.encode(), bad_values[(i + j) % 5],
                                  D.MAV_PARAM_TYPE_REAL32)
            sent += 1
        gs.mav.param_request_list_send(gs.sysid, 1)
        sent += 1
        if i % 5 == 0:
            follower()(gs)
        if i % 100 == 0:
            gs.heartbeat()
        gs.pump()
        world.run_until(world.time_us + 10_000)
    return sent


FLOODS = [
    # (case, radio, PARAM_SETs per 10 ms, what must hold)
    # Wi-Fi carries all of it: everything as normal
    pytest.param("wifi_400_per_s", "wifi", 3, "all", id="wifi_400_per_s"),
    # the 57600 baud radio saturates on the way up: setpoints are crowded out, so the blimp falls
    # back to HOLD; loop rate, height and every parameter stay as they were, and heartbeats and
    # telemetry keep coming down (the firmware sheds parameter answers first: link.c reply budget)
    pytest.param("telemetry57600", "telemetry57600", 3, "telemetry", id="telemetry57600"),
]


@pytest.mark.parametrize("case,radio,per_tick,expect", FLOODS)
def test_parameter_flood_keeps_loop_telemetry_and_parameters(case, radio, per_tick, expect):
    with World(1, seed=13, scenario="line", cameras=False, radio=radio) as world:
        gs = Pymav(world, 1)
        wait_until_armed(world, gs)
        fly(world, [gs], 6.0, follower())
        table0 = param_table(world, gs)
        assert len(table0) > 50
        st0, counts0 = gs.latest["BLIMP_STATE"], dict(gs.counts)
        heights = []
        seconds = 5.0
        sent = 0
        for _ in range(5):
            sent += flood(world, gs, sorted(table0), seconds / 5, per_tick)
            heights.append(altimeter_height_m(world)[0])
        st1 = gs.latest["BLIMP_STATE"]
        states = gs.counts["BLIMP_STATE"] - counts0["BLIMP_STATE"]
        beats = gs.counts["HEARTBEAT"] - counts0.get("HEARTBEAT", 0)
        answers = gs.counts.get("PARAM_VALUE", 0) - counts0.get("PARAM_VALUE", 0)
        fly(world, [gs], 2.0, follower())          # let the queued answers drain
        table1 = param_table(world, gs, 6.0)
        print(f"{case}: {sent} flood messages in {seconds} s; BLIMP_STATE {states}, "
              f"HEARTBEAT {beats}, PARAM_VALUE {answers}, "
              f"overruns +{st1.loop_overruns - st0.loop_overruns}, "
              f"loop_rate {st1.loop_rate_hz} Hz, height {min(heights):.3f}..{max(heights):.3f}")
        assert sent / seconds >= 300
        # the flood reached it and was served: the list streams at 50/s, the other answers are
        # shed to 10/s by the firmware's reply budget (link.c) so telemetry keeps its place
        assert answers > (200 if radio == "wifi" else 100)
        assert st1.loop_rate_hz == st0.loop_rate_hz == 100
        assert st1.loop_overruns == st0.loop_overruns        # the loop kept its rate
        assert st1.armed == 1
        assert max(abs(h - H0) for h in heights) < 0.1
        # no value was taken (a PARAM_VALUE lost on the radio is only missing, not changed)
        common = sorted(set(table0) & set(table1))
        assert len(common) >= len(RANGES) - 3
        assert {k: table1[k] for k in common} == {k: table0[k] for k in common}
        assert all(RANGES[k][0] <= table1[k] <= RANGES[k][1] for k in table1)
        assert beats >= 4                                        # 1 Hz heartbeats kept coming
        assert states >= 0.8 * 20 * seconds                      # and 20 Hz telemetry
        if expect == "all":
            assert st1.mode == D.BLIMP_SETPOINT_MODE_FOLLOWER    # its setpoints got through
        else:
            assert st1.mode in (D.BLIMP_SETPOINT_MODE_FOLLOWER, D.BLIMP_SETPOINT_MODE_HOLD)


STUCK = [
    # (case, altimeter stuck at its reading, height target [m], ALTIMETER_STUCK expected)
    ("stuck_while_climbing", True, 1.5, True),     # the accelerometer says it moved: flagged
    ("working_while_climbing", False, 1.5, False),  # same flight, working sensor: never flagged
    ("stuck_while_hovering", True, H0, False),     # no motion to contradict it: not flagged
]


@pytest.mark.parametrize("case,stuck,target_m,flagged", STUCK, ids=[c[0] for c in STUCK])
def test_stuck_altimeter_is_noticed_and_reported(case, stuck, target_m, flagged):
    flag = D.BLIMP_ESTIMATOR_ALTIMETER_STUCK
    with World(1, seed=17, scenario="line", cameras=False, radio="ideal") as world:
        gs = Pymav(world, 1)
        wait_until_armed(world, gs)
        fly(world, [gs], 6.0, follower())
        assert not gs.latest["BLIMP_STATE"].estimator_health & flag
        if stuck:   # the fault hook: the sensor keeps reporting its current true range
            world.altimeter.stuck_range_m[0] = float(world.altimeter.true_range_m(world.af)[0])
        t0 = world.time_us
        seen_us, truth = None, []
        for _ in range(60):                       # 6 s
            fly(world, [gs], 0.1, follower(height_m=target_m))
            truth.append(altimeter_height_m(world)[0])
            if seen_us is None and gs.latest["BLIMP_STATE"].estimator_health & flag:
                seen_us = world.time_us - t0
        st = gs.latest["BLIMP_STATE"]
        print(f"{case}: flagged after {None if seen_us is None else seen_us * 1e-6} s, "
              f"health 0x{st.estimator_health:02x}, failsafe 0x{st.failsafe:02x}, "
              f"est {st.height_m:.2f} m, truth {min(truth):.2f}..{max(truth):.2f} m")
        assert (seen_us is not None) == flagged
        if flagged:   # within ALT_STUCK_TIME (1 s) + a telemetry period or two; reported
            assert seen_us <= 1.5e6
            assert not st.estimator_health & D.BLIMP_ESTIMATOR_HEIGHT_OK
            assert st.failsafe & D.BLIMP_FAILSAFE_ESTIMATOR
        assert st.armed == 1 and np.isfinite(world.af.p).all()
        assert 0.3 < min(truth) and max(truth) < 2.5  # it did not run away on the bad sensor
