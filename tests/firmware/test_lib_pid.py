"""PID (firmware/lib/pid.c) through ctypes: output limits, anti-windup, derivative on measurement
(no kick on a setpoint step), D filter, measured-rate D, bad input, reset."""

from __future__ import annotations

import ctypes as C
import math

import pytest

from .test_lib_layout import PidInput, PidParams, PidState, bind

DT = 0.01


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def params(**kw) -> PidParams:
    base = dict(kp=1.0, ki=0.5, kd=0.2, d_tau_s=0.0, i_max=0.5, out_min=-1.0, out_max=1.0)
    base.update(kw)
    return PidParams(**base)


def fresh(lib) -> PidState:
    s = PidState()
    lib.pid_reset(C.byref(s))
    return s


def step(lib, s, p, sp, meas, rate=None, ff=0.0, dt=DT) -> float:
    inp = PidInput(setpoint=sp, measurement=meas, measurement_rate=rate or 0.0, feedforward=ff,
                   has_rate=rate is not None)
    return lib.pid_update(C.byref(s), C.byref(p), C.byref(inp), dt)


@pytest.mark.parametrize("sp,meas,expected", [
    (10.0, 0.0, 1.0),     # large positive error: held at out_max
    (-10.0, 0.0, -0.4),   # large negative error: held at an asymmetric out_min
    (0.3, 0.0, 0.3),      # inside the limits: kp * error
])
def test_output_saturates_at_limits(lib, sp, meas, expected):
    s, p = fresh(lib), params(ki=0.0, out_min=-0.4)
    out = step(lib, s, p, sp, meas)
    assert out == pytest.approx(expected, abs=1e-6)
    assert s.saturated == (abs(expected) != pytest.approx(0.3))


def test_integrator_does_not_wind_up_while_saturated(lib):
    s, p = fresh(lib), params(kp=0.05, ki=1.0, i_max=5.0)
    for _ in range(1000):  # 10 s with error 10: p = 0.5, the integral fills the rest
        out = step(lib, s, p, 10.0, 0.0)
    assert out == pytest.approx(1.0)
    # Conditional integration stopped the integral where p + i met out_max (0.5), far below
    # what the clamp alone would allow (5.0).
    assert s.integral == pytest.approx(0.5, abs=0.01)
    # The error reverses: the output leaves saturation at once instead of unwinding for seconds.
    out = step(lib, s, p, -0.5, 0.0)
    assert out < 0.5


@pytest.mark.parametrize("i_max", [0.1, 0.3])
def test_integrator_is_clamped(lib, i_max):
    # Small steady error below saturation: the integral grows to i_max and stops there.
    s, p = fresh(lib), params(kp=0.1, ki=1.0, i_max=i_max)
    for _ in range(2000):
        step(lib, s, p, 0.5, 0.0)
    assert s.integral == pytest.approx(i_max)
    assert s.out == pytest.approx(0.05 + i_max)


def test_setpoint_step_gives_no_derivative_kick(lib):
    s, p = fresh(lib), params(ki=0.0, kd=5.0, out_min=-100.0, out_max=100.0)
    for _ in range(10):
        step(lib, s, p, 0.0, 0.0)
    out = step(lib, s, p, 1.0, 0.0)  # setpoint jumps by 1
    assert out == pytest.approx(1.0)  # kp * 1 only: D acts on the (still) measurement
    assert s.d_term == 0.0


def test_derivative_acts_on_measurement(lib):
    s, p = fresh(lib), params(kp=0.0, ki=0.0, kd=0.5, out_min=-100.0, out_max=100.0)
    step(lib, s, p, 0.0, 0.0)
    out = step(lib, s, p, 0.0, 0.01)  # measurement rises at 1 unit/s
    assert out == pytest.approx(-0.5, rel=1e-3)


def test_first_update_has_no_derivative(lib):
    # After a reset the previous measurement is unknown: no D from a made-up difference.
    s, p = fresh(lib), params(kp=0.0, ki=0.0, kd=10.0)
    assert step(lib, s, p, 0.0, 5.0) == 0.0


def test_derivative_filter_smooths_a_measurement_step(lib):
    raw, filt = fresh(lib), fresh(lib)
    p_raw = params(kp=0.0, ki=0.0, kd=0.1, out_min=-100.0, out_max=100.0)
    p_filt = params(kp=0.0, ki=0.0, kd=0.1, d_tau_s=0.1, out_min=-100.0, out_max=100.0)
    for s, p in ((raw, p_raw), (filt, p_filt)):
        step(lib, s, p, 0.0, 0.0)
    first_raw = step(lib, raw, p_raw, 0.0, 0.1)
    first_filt = step(lib, filt, p_filt, 0.0, 0.1)
    assert first_raw == pytest.approx(-1.0, rel=1e-3)
    assert -0.1 < first_filt < 0.0  # dt / (tau + dt) of it


def test_measured_rate_is_used_for_derivative(lib):
    # Pitch loop style: D from the gyro rate, not from differencing the angle.
    s, p = fresh(lib), params(kp=0.0, ki=0.0, kd=0.5)
    assert step(lib, s, p, 0.0, 0.0, rate=0.4) == pytest.approx(-0.2)
    assert step(lib, s, p, 0.0, 3.0, rate=0.0) == pytest.approx(0.0)  # angle jump ignored


def test_feedforward_is_added_inside_limits(lib):
    s, p = fresh(lib), params(ki=0.0)
    assert step(lib, s, p, 0.2, 0.0, ff=0.3) == pytest.approx(0.5)
    assert step(lib, s, p, 0.2, 0.0, ff=3.0) == pytest.approx(1.0)


@pytest.mark.parametrize("sp,meas,rate,dt", [
    (math.nan, 0.0, None, DT),   # NaN setpoint
    (0.0, math.inf, None, DT),   # Inf measurement
    (0.0, 0.0, math.nan, DT),    # NaN gyro rate
    (0.0, 0.0, None, 0.0),       # zero dt
])
def test_bad_input_leaves_state_and_outputs_zero(lib, sp, meas, rate, dt):
    s, p = fresh(lib), params()
    step(lib, s, p, 1.0, 0.5)
    before = bytes(s)
    assert step(lib, s, p, sp, meas, rate=rate, dt=dt) == 0.0
    assert bytes(s) == before


def test_reset_clears_integrator_and_history(lib):
    s, p = fresh(lib), params()
    for _ in range(100):
        step(lib, s, p, 0.2, 0.0)
    assert s.integral > 0.0
    lib.pid_reset(C.byref(s))
    assert s.integral == 0.0 and not s.has_prev


def test_reset_state_is_all_zeros(lib):
    # control_reset zeroes its loops' states instead of resetting each (pid.h)
    s = PidState.from_buffer_copy(b"\xa5" * C.sizeof(PidState))
    lib.pid_reset(C.byref(s))
    assert bytes(s) == bytes(C.sizeof(PidState))


def test_height_loop_defaults_hold_height_in_a_simulated_blimp(lib):
    # Paper eq. 7 on a 0.2 kg (with added mass) blimp, 0.01 N of residual weight, linear drag:
    # reaches a 0.5 m height step without overshooting much and settles on it (integral trims).
    p = PidParams()
    lib.pid_params_height_default(C.byref(p))
    s = fresh(lib)
    m, drag, weight = 0.2, 0.05, 0.01
    h, v = 1.0, 0.0
    peak = h
    for _ in range(round(60.0 / DT)):
        f_up = step(lib, s, p, 1.5, h, rate=v)
        a = (f_up - weight - drag * v) / m
        v += a * DT
        h += v * DT
        peak = max(peak, h)
    assert h == pytest.approx(1.5, abs=0.01)
    assert peak < 1.5 + 0.15
    assert s.integral == pytest.approx(weight, abs=2e-3)
