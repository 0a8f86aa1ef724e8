"""The radio's dead time (groundstation/delay.py): the own-motion model against closed-form
solutions, and the Pipeline steering on the track predicted to when its setpoint lands."""

from __future__ import annotations

import dataclasses
import math

import pytest

from groundstation.config import Gains
from groundstation.delay import STEP_S, AirframeModel, OwnMotion, airframe_model

# no damping, no drag, no rotor lag: the yaw is a double integrator, the surge one too
BARE = AirframeModel(yaw_inertia_kg_m2=0.004, yaw_damping_nm_s=0.0, yaw_fin_damping_nm_s2=0.0,
                     yaw_drag_nm_s2=0.0, surge_mass_kg=0.1, surge_drag_n_per_m_s=0.0,
                     surge_drag_n_s2_per_m2=0.0, rotor_time_constant_s=0.0)


def test_the_model_is_the_gains_airframe():
    g = Gains()
    m = airframe_model(g)
    assert (m.yaw_inertia_kg_m2, m.surge_mass_kg, m.rotor_time_constant_s) == \
        (g.yaw_inertia_kg_m2, g.surge_mass_kg, g.rotor_time_constant_s)


def test_without_a_yaw_rate_nothing_is_predicted():
    own = OwnMotion(BARE)
    own.on_setpoint(0.0, 0.01, 0.0)
    assert own.motion(0.0, 0.3, 0.1, 0.1) is None
    own.on_yaw_rate(0.05, math.nan)           # a NaN rate is no rate
    assert own.motion(0.0, 0.3, 0.1, 0.1) is None


def test_a_steady_rate_turns_the_blimp_by_rate_times_time():
    own = OwnMotion(BARE)
    own.on_yaw_rate(1.0, 0.4)
    got = own.motion(1.0, 1.5, 0.3, 0.3)
    assert got.turned_rad == pytest.approx(0.4 * 0.5, abs=1e-9)
    assert got.rate_rad_s == pytest.approx(0.4) and got.advance_m == 0.0


@pytest.mark.parametrize("up_s", [0.0, 0.1, 0.3])
def test_a_torque_acts_one_uplink_latency_after_it_was_sent(up_s):
    """A torque tau sent at 0 reaches the undamped yaw at up_s: r = tau/J (t - up), turned
    tau/(2J) (t - up)^2 by t (to the model's Euler steps: the rotors take the command at the
    end of a step, so the turn runs up to two steps late)."""
    tau, J = 0.004, BARE.yaw_inertia_kg_m2
    own = OwnMotion(BARE)
    own.on_yaw_rate(0.0, 0.0)
    own.on_setpoint(0.0, tau, 0.0)
    t1 = 0.6
    got = own.motion(0.0, t1, up_s, 0.0)
    assert got.rate_rad_s == pytest.approx(tau / J * (t1 - up_s), abs=tau / J * STEP_S)
    assert got.turned_rad == pytest.approx(tau / (2 * J) * (t1 - up_s) ** 2,
                                           abs=2 * tau / J * STEP_S * t1)
    # nothing moves before it lands
    assert own.motion(0.0, up_s, up_s, 0.0).turned_rad == pytest.approx(0.0, abs=1e-12)


def test_the_rate_is_run_from_when_it_was_measured():
    """A rate that arrives down_s late was measured down_s earlier: a torque that landed in
    between has changed it since."""
    tau, J = 0.004, BARE.yaw_inertia_kg_m2
    own = OwnMotion(BARE)
    own.on_setpoint(0.0, tau, 0.0)
    own.on_yaw_rate(0.5, 0.0)        # measured at 0.2 (down 0.3): the torque acts since 0.1
    got = own.motion(0.5, 0.5, 0.1, 0.3)
    assert got.rate_rad_s == pytest.approx(tau / J * 0.3, abs=tau / J * STEP_S)


def test_damping_and_the_rotor_lag_slow_the_response():
    tau = 0.004
    damped = dataclasses.replace(BARE, yaw_damping_nm_s=0.004)
    lagged = dataclasses.replace(BARE, rotor_time_constant_s=0.08)
    rates = {}
    for name, model in (("bare", BARE), ("damped", damped), ("lagged", lagged)):
        own = OwnMotion(model)
        own.on_yaw_rate(0.0, 0.0)
        own.on_setpoint(0.0, tau, 0.0)
        rates[name] = own.motion(0.0, 1.0, 0.0, 0.0).rate_rad_s
    # damped: r -> tau/c (1 - exp(-c t / J)) = 1 (1 - e^-1) at t = J/c = 1 s
    assert rates["damped"] == pytest.approx(1.0 - math.exp(-1.0), rel=0.02)
    # lagged: tau/J (t - T (1 - e^(-t/T))) = 1 x (1 - 0.08) at 1 s
    assert rates["lagged"] == pytest.approx(1.0 - 0.08, rel=0.02)
    assert rates["bare"] == pytest.approx(1.0, rel=0.02)


def test_a_forward_force_in_flight_advances_the_blimp_beyond_its_speed_now():
    """F sent at 0 lands at up = 0.2: from t0 = 0.2 on, u = F/M (t - 0.2); advance over
    [0.2, 0.7] beyond the speed at 0.2 (zero) = F/(2M) 0.5^2; the speed changes by F/M 0.5."""
    F, M = 0.01, BARE.surge_mass_kg
    own = OwnMotion(BARE)
    own.on_yaw_rate(0.2, 0.0)
    own.on_setpoint(0.0, 0.0, F)
    got = own.motion(0.2, 0.7, 0.2, 0.0)
    assert got.speed_change_m_s == pytest.approx(F / M * 0.5, abs=F / M * 2 * STEP_S)
    assert got.advance_m == pytest.approx(F / (2 * M) * 0.25, abs=F / M * 2 * STEP_S)


def test_a_span_too_long_or_backwards_is_not_predicted():
    own = OwnMotion(BARE)
    own.on_yaw_rate(0.0, 0.1)
    assert own.motion(0.5, 0.4, 0.1, 0.1) is None
    assert own.motion(0.0, 2.0, 0.1, 0.1) is None         # over HORIZON_MAX_S
    assert own.motion(10.0, 10.2, 0.1, 0.1) is None        # a rate from 10 s ago


def test_a_non_finite_setpoint_is_taken_as_nothing_sent():
    own = OwnMotion(BARE)
    own.on_yaw_rate(0.0, 0.0)
    own.on_setpoint(0.0, math.inf, math.nan)
    got = own.motion(0.0, 0.5, 0.0, 0.0)
    assert got.turned_rad == 0.0 and got.advance_m == 0.0


def test_the_record_is_bounded():
    own = OwnMotion(BARE)
    for k in range(2000):
        own.on_setpoint(k * 0.05, 0.0, 0.0)
    assert len(own.sent) < 70                  # 3 s of 20 Hz setpoints, and one before


def test_a_resumed_run_gives_what_a_fresh_one_gives():
    """motion() resumes the forward speed from where its last call began the yaw run; over a
    record that nothing has been dropped from yet, that is the same arithmetic as running the
    whole record again: the same numbers (to rounding: the step times are sums either way)."""
    g = Gains()
    own = OwnMotion(airframe_model(g))
    lat = 0.3
    for k in range(50):                            # 2.5 s of 20 Hz, a rate each step
        t = 0.05 * k
        own.on_setpoint(t, 0.01 * math.sin(0.7 * k), 0.05 * math.cos(0.3 * k))
        own.on_yaw_rate(t, 0.2 * math.sin(0.5 * k))
        got = own.motion(t - 0.07, t + lat, lat, lat)
        fresh = OwnMotion(own.model)
        fresh.sent, fresh.rate = own.sent.copy(), own.rate
        again = fresh.motion(t - 0.07, t + lat, lat, lat)
        assert dataclasses.astuple(got) == pytest.approx(dataclasses.astuple(again), rel=1e-9,
                                                         abs=1e-12), (k, got, again)
    assert own.first == 0


def test_the_prediction_is_switched_on_by_the_latency_with_hysteresis():
    """[gains] latency_compensation_min_s (0.1 s): on from it, off again below 0.8 of it (a
    latency near the threshold must not flip it each second); off with latency_compensation
    false; always on with a minimum of 0."""
    from groundstation.app import Pipeline
    from groundstation.config import sitl_config

    pipe = Pipeline(sitl_config(3))
    steps = [(0.01, False), (0.05, False), (0.1, True), (0.09, True), (0.081, True),
             (0.079, False), (0.09, False), (0.3, True)]
    for latency, on in steps:
        pipe.set_latency(2, latency)
        assert pipe.compensates(2) is on, (latency, on)
    assert not pipe.compensates(3)                     # per blimp
    assert pipe.set_latency(2, 0.3) is False           # unchanged: no record to write
    for damaged in (math.nan, math.inf, -0.2):          # not a latency: not taken
        assert pipe.set_latency(2, damaged) is False
        assert pipe.latency_s[2] == pytest.approx(0.3) and pipe.compensates(2)
    cfg = sitl_config(3)
    off = Pipeline(dataclasses.replace(cfg, gains=dataclasses.replace(
        cfg.gains, latency_compensation=False)))
    off.set_latency(2, 0.3)
    assert not off.compensates(2)
    always = Pipeline(dataclasses.replace(cfg, gains=dataclasses.replace(
        cfg.gains, latency_compensation_min_s=0.0)))
    assert always.compensates(2)
