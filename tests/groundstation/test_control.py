"""Follower control, paper eqs (4)-(8): the PID step (output limits, anti-windup, derivative on
measurement) and the sign conventions of the follower setpoint (too far -> forward; leader to
the right -> nose right; height from the leader)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from groundstation.config import Formation, Gains, PidGains
from groundstation.control import (
    FollowerInputs,
    FollowerState,
    PidState,
    SetpointMode,
    follower_step,
    forward_feed_forward,
    height_target,
    pid_step,
    search_setpoint,
)
from groundstation.estimate import TrackEstimate

P_ONLY = PidGains(kp=2.0, out_min=-1.0, out_max=1.0)


def run(g: PidGains, setpoint, measurement, steps, dt=0.05, state=None):
    state = state or PidState()
    out = []
    for k in range(steps):
        m = measurement(k) if callable(measurement) else measurement
        state, u = pid_step(state, g, setpoint, m, dt)
        out.append(u)
    return state, out


PID_CASES = [
    # (what, gains, setpoint, measurement, expected first output)
    ("reverse_acting_p", P_ONLY, 1.0, 0.8, 2.0 * 0.2),
    ("direct_acting_p", replace(P_ONLY, direct_acting=True), 1.0, 0.8, -2.0 * 0.2),
    ("saturates_high", P_ONLY, 10.0, 0.0, 1.0),
    ("saturates_low", P_ONLY, -10.0, 0.0, -1.0),
]


@pytest.mark.parametrize("what,g,sp,m,first", PID_CASES, ids=[c[0] for c in PID_CASES])
def test_pid_proportional_and_limits(what, g, sp, m, first):
    _, out = run(g, sp, m, 1)
    assert out[0] == pytest.approx(first)


def test_integral_is_frozen_while_saturated():
    # anti-windup: 10 s pinned at the limit must not wind the integral up
    g = PidGains(kp=1.0, ki=1.0, out_min=-1.0, out_max=1.0, integral_limit=1.0)
    state, out = run(g, 5.0, 0.0, 200)
    assert all(u == 1.0 for u in out)
    assert state.integral == pytest.approx(0.0)
    # so the output leaves the limit as soon as the error reverses
    _, out = run(g, 0.0, 0.5, 1, state=state)
    assert out[0] < 0


def test_integral_is_bounded():
    g = PidGains(kp=0.0, ki=1.0, out_min=-10.0, out_max=10.0, integral_limit=0.3)
    state, out = run(g, 1.0, 0.0, 100)
    assert state.integral == pytest.approx(0.3)
    assert out[-1] == pytest.approx(0.3)


def test_integral_removes_a_steady_error():
    # a plant x' = u - 0.5 (a constant disturbance): P alone leaves an offset, PI removes it
    g = PidGains(kp=1.0, ki=0.8, out_min=-2.0, out_max=2.0, integral_limit=2.0)
    state, x = PidState(), 0.0
    for _ in range(2000):
        state, u = pid_step(state, g, 1.0, x, 0.01)
        x += (u - 0.5) * 0.01
    assert x == pytest.approx(1.0, abs=0.01)


def test_derivative_acts_on_measurement_not_setpoint():
    g = PidGains(kp=0.0, kd=1.0, out_min=-100.0, out_max=100.0, derivative_tau_s=0.0)
    state, _ = run(g, 0.0, 0.0, 3)
    # a setpoint step: no derivative kick
    state, u = pid_step(state, g, 5.0, 0.0, 0.05)
    assert u == 0.0
    # the measurement rising at 2 units/s: -kd * 2 (reverse acting)
    state, u = pid_step(state, g, 5.0, 0.1, 0.05)
    assert u == pytest.approx(-2.0)


def test_non_finite_measurement_keeps_the_state():
    g = PidGains(kp=1.0, ki=1.0, out_min=-1.0, out_max=1.0)
    state, _ = run(g, 1.0, 0.5, 10)
    same, u = pid_step(state, g, 1.0, math.nan, 0.05)
    assert same == state and math.isfinite(u)


def track(distance=1.5, range_rate=0.0, bearing=0.0, y=0.0, valid=True,
          sigma=0.01) -> TrackEstimate:
    return TrackEstimate(1, distance, range_rate, bearing, 0.0, y, 0.0, valid, valid, sigma)


RANGE_GATE_CASES = [
    # (what, distance sigma [m], whether the distance and speed loops drive forward force)
    ("observed_range_drives", 0.14, True),
    ("unobserved_range_only_turns", 0.16, False),
    ("nan_sigma_only_turns", math.nan, False),
]


@pytest.mark.parametrize("what,sigma,drives", RANGE_GATE_CASES,
                         ids=[c[0] for c in RANGE_GATE_CASES])
def test_a_drifting_range_gives_no_forward_drive(what, sigma, drives):
    # too far (2.2 m) and to the right: forward and nose right, but with the range unobserved
    # (bearing-only, clipped detections) only the turn remains and the loops keep their state
    st = FollowerState()
    st2, sp = follower_step(st, Gains(), Formation(range_sigma_max_m=0.15), 2,
                            FollowerInputs(track(distance=2.2, bearing=0.3, sigma=sigma), 1.2,
                                           0.0, 1.2), 0.05)
    assert sp.torque_z_nm > 0.0 and sp.height_m == pytest.approx(1.2)
    assert (sp.force_x_n > 0.0 and sp.pitch_rad > 0.0) is drives
    if not drives:
        assert sp.force_x_n == 0.0 and sp.pitch_rad == 0.0
        assert (st2.distance, st2.speed, st2.v_h_cmd_m_s) == (st.distance, st.speed, 0.0)


SIGN_CASES = [
    # (what, track, sign of force_x, sign of pitch, sign of torque)
    ("too_far_goes_forward", track(distance=2.2), +1, +1, 0),
    ("too_near_backs_off", track(distance=1.0), -1, -1, 0),
    ("leader_right_turns_right", track(bearing=0.3), 0, 0, +1),
    ("leader_left_turns_left", track(bearing=-0.3), 0, 0, -1),
    ("closing_fast_brakes", track(range_rate=-0.5), -1, -1, 0),
    ("at_setpoint_does_nothing", track(), 0, 0, 0),
]


def sign(v: float, eps: float = 1e-9) -> int:
    return 0 if abs(v) < eps else (1 if v > 0 else -1)


@pytest.mark.parametrize("what,tr,fx,pitch,tau", SIGN_CASES, ids=[c[0] for c in SIGN_CASES])
def test_follower_sign_conventions(what, tr, fx, pitch, tau):
    _, sp = follower_step(FollowerState(), Gains(), Formation(), 2,
                          FollowerInputs(tr, 1.2, 0.0, 1.2), 0.05)
    assert sp.mode is SetpointMode.FOLLOWER and sp.target_sysid == 2
    assert (sign(sp.force_x_n), sign(sp.pitch_rad), sign(sp.torque_z_nm)) == (fx, pitch, tau)


def test_follower_outputs_respect_their_limits():
    gains = Gains()
    _, sp = follower_step(FollowerState(), gains, Formation(), 2,
                          FollowerInputs(track(distance=9.0, bearing=1.2, range_rate=2.0),
                                         1.2), 0.05)
    assert abs(sp.pitch_rad) <= gains.speed.out_max
    assert abs(sp.torque_z_nm) <= gains.yaw.out_max
    assert abs(sp.force_x_n) <= gains.force_x_max_n


def test_follower_needs_a_valid_track():
    with pytest.raises(ValueError):
        follower_step(FollowerState(), Gains(), Formation(), 2,
                      FollowerInputs(track(valid=False), 1.2), 0.05)


def test_feed_forward_inverts_eq4():
    # F = m a / cos(theta) + drag v: half the pitch limit asks for half the acceleration
    g = Gains(mass_kg=0.3, accel_max_m_s2=0.2, drag_n_per_m_s=0.1, force_x_max_n=1.0)
    half = g.speed.out_max / 2
    assert forward_feed_forward(g, half, 0.0) == pytest.approx(0.3 * 0.1)
    assert forward_feed_forward(g, half, 0.0, own_pitch_rad=0.3) == pytest.approx(
        0.3 * 0.1 / math.cos(0.3))
    assert forward_feed_forward(g, 0.0, 0.4) == pytest.approx(0.1 * 0.4)


def test_the_leaders_force_is_added_and_the_sum_kept_within_the_limit():
    # the same step with whom it follows flying at 0.03 N: exactly 0.03 N more forward force
    # (the loops' state and pitch are the same); a force that would pass the limit is clamped
    gains = Gains()
    tr = track(distance=1.6, bearing=0.0, range_rate=0.0)
    st0, sp0 = follower_step(FollowerState(), gains, Formation(), 2,
                             FollowerInputs(tr, 1.2, 0.0, 1.2), 0.05)
    st1, sp1 = follower_step(FollowerState(), gains, Formation(), 2,
                             FollowerInputs(tr, 1.2, 0.0, 1.2, leader_force_n=0.03), 0.05)
    assert sp1.force_x_n == pytest.approx(sp0.force_x_n + 0.03)
    assert (sp1.pitch_rad, sp1.torque_z_nm, st1) == (sp0.pitch_rad, sp0.torque_z_nm, st0)
    _, big = follower_step(FollowerState(), gains, Formation(), 2,
                           FollowerInputs(tr, 1.2, 0.0, 1.2,
                                          leader_force_n=2 * gains.force_x_max_n), 0.05)
    assert big.force_x_n == gains.force_x_max_n


@pytest.mark.parametrize("bearing", [0.5, -0.5, 0.4, -0.4])
def test_a_leader_near_the_frames_edge_gets_the_yaw_loops_whole_torque(bearing):
    # beyond edge_guard_rad (0.45 rad of the 0.61 half field of view) the follower turns
    # toward its leader at the yaw loop's limit, which eq (8)'s PID alone reaches only at a
    # 0.6 rad error; within it, eq (8) as it is; edge_guard_rad 0 turns the guard off
    gains, f = Gains(), Formation()
    tr = track(distance=1.5, bearing=bearing, range_rate=0.0)
    _, plain = follower_step(FollowerState(), gains, replace(f, edge_guard_rad=0.0), 2,
                             FollowerInputs(tr, 1.2, 0.0, 1.2), 0.05)
    _, guarded = follower_step(FollowerState(), gains, f, 2,
                               FollowerInputs(tr, 1.2, 0.0, 1.2), 0.05)
    assert 0.0 < abs(plain.torque_z_nm) < gains.yaw.out_max
    assert math.copysign(1.0, plain.torque_z_nm) == math.copysign(1.0, bearing)
    if abs(bearing) > f.edge_guard_rad:
        assert guarded.torque_z_nm == (gains.yaw.out_max if bearing > 0 else gains.yaw.out_min)
    else:
        assert guarded == plain
    assert (guarded.force_x_n, guarded.pitch_rad) == (plain.force_x_n, plain.pitch_rad)


HEIGHT_CASES = [
    # (what, inputs, expected height target)
    ("leader_telemetry_first", FollowerInputs(track(y=0.2), 1.0, 0.0, 1.4), 1.4),
    ("else_camera_offset", FollowerInputs(track(y=0.2), 1.0, 0.0, None), 0.8),
    ("else_formation_default", FollowerInputs(None, None, 0.0, None), Formation().height_m),
]


@pytest.mark.parametrize("what,inp,expected", HEIGHT_CASES, ids=[c[0] for c in HEIGHT_CASES])
def test_height_target(what, inp, expected):
    # camera y is positive below: a leader 0.2 m below us wants us 0.2 m lower
    assert height_target(inp, Formation()) == pytest.approx(expected)


def test_non_finite_inputs_give_hold_not_zero():
    # a NaN altimeter height and no leader height: holding beats a height target of 0 m
    tr = track()
    _, sp = follower_step(FollowerState(), Gains(), Formation(), 2,
                          FollowerInputs(tr, math.nan, 0.0, None), 0.05)
    assert sp.mode is SetpointMode.HOLD
    assert search_setpoint(2, Gains(), Formation(), math.nan, 1.0).mode is SetpointMode.HOLD


def test_a_long_search_backs_away_now_and_then():
    # turning finds nothing closer than the camera can see whole: after search_backoff_after_s
    # (12 s here) the search backs away for search_backoff_s (3 s) of every 12 s, not turning
    g, f = Gains(), Formation(search_backoff_after_s=12.0, search_backoff_s=3.0)
    for searched_s, backs in ((0.0, False), (11.9, False), (12.0, True), (14.9, True),
                              (15.1, False), (23.9, False), (24.0, True), (27.1, False)):
        sp = search_setpoint(3, g, f, 1.1, direction=0.2, searched_s=searched_s)
        assert (sp.force_x_n < 0.0) is backs, searched_s
        assert (sp.torque_z_nm == 0.0) is backs and sp.height_m == 1.1
        if backs:
            assert sp.force_x_n == -g.search_backoff_n


def test_search_rotates_toward_the_last_bearing():
    g = Gains()
    left = search_setpoint(3, g, Formation(), 1.1, direction=-0.4)
    right = search_setpoint(3, g, Formation(), 1.1, direction=0.2)
    assert left.torque_z_nm == -g.search_torque_nm and right.torque_z_nm == g.search_torque_nm
    assert left.force_x_n == 0.0 and left.height_m == 1.1
