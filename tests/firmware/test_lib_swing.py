"""Swing reducer (firmware/lib/swing.c) through ctypes. The blimp's pitch swing is simulated here as
a damped pendulum, I th'' = -c th' - k sin(th) + tau, with the reducer's torque fed back at the
100 Hz loop rate; its logarithmic decrement with the reducer on must be clearly larger than off.
Also: washout (a slow commanded pitch change is not fought), deadband, limits, bad input."""

from __future__ import annotations

import ctypes as C
import math

import pytest

from .test_lib_layout import SwingInput, SwingParams, SwingState, bind

DT = 0.01       # [s] control loop
SUBSTEPS = 10   # physics at 1 kHz
# Default 0.8 m airframe (firmware/lib/swing.c): k = m g l, I with added mass.
K_NM_RAD = 0.11 * 9.81 * 0.05
I_KG_M2 = 0.008
ZETA_AIR = 0.03  # the envelope's own aerodynamic damping: light


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def default_params(lib) -> SwingParams:
    p = SwingParams()
    lib.swing_params_default(C.byref(p))
    return p


def simulate(lib, p: SwingParams | None, theta0: float, seconds: float = 15.0):
    """Pitch angle samples at the loop rate and the torques applied (reducer off when p is None)."""
    c = 2.0 * ZETA_AIR * math.sqrt(K_NM_RAD * I_KG_M2)
    s = SwingState()
    lib.swing_reset(C.byref(s))
    th, w = theta0, 0.0
    thetas, torques = [], []
    for _ in range(round(seconds / DT)):
        tau = 0.0
        if p is not None:
            inp = SwingInput(roll_rate_rad_s=0.0, pitch_rate_rad_s=w)
            tau = lib.swing_update(C.byref(s), C.byref(p), C.byref(inp), DT)
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):  # semi-implicit Euler
            w += (-c * w - K_NM_RAD * math.sin(th) + tau) / I_KG_M2 * h
            th += w * h
        thetas.append(th)
        torques.append(tau)
    return thetas, torques


def peaks(x: list[float]) -> list[float]:
    return [x[i] for i in range(1, len(x) - 1) if x[i - 1] < x[i] >= x[i + 1] and x[i] > 0]


def log_decrement(theta0: float, thetas: list[float]) -> float:
    """ln(A0 / A1) of the first swing (the release point is the first peak)."""
    return math.log(theta0 / peaks(thetas)[0])


@pytest.mark.parametrize("theta0,pitch_max_nm,min_ratio", [
    (0.15, None, 5.0),    # a gust tipped it 9 deg
    (0.3, None, 5.0),     # a hard stop after full forward thrust
    (0.6, None, 5.0),     # a violent 34 deg swing
    (0.6, 0.004, 2.0),    # the same with the torque limit cut to a third: limited, still damped
])
def test_reducer_damps_pendulum_swing(lib, theta0, pitch_max_nm, min_ratio):
    p = default_params(lib)
    if pitch_max_nm is not None:
        p.pitch_max_nm = pitch_max_nm
    off, _ = simulate(lib, None, theta0)
    on, torques = simulate(lib, p, theta0)
    d_off = log_decrement(theta0, off)
    d_on = log_decrement(theta0, on)
    assert d_off == pytest.approx(2 * math.pi * ZETA_AIR, rel=0.15)  # the model is right
    assert d_on > min_ratio * d_off
    assert max(abs(t) for t in torques) <= p.pitch_max_nm + 1e-7
    # And the swing is essentially gone after 10 s with it (off: still most of it).
    assert max(abs(x) for x in on[-500:]) < 0.02
    assert max(abs(x) for x in off[-500:]) > 0.3 * theta0


def test_reset_state_is_all_zeros(lib):
    # control_reset zeroes the reducer's state instead of resetting it (swing.h)
    s = SwingState.from_buffer_copy(b"\xa5" * C.sizeof(SwingState))
    lib.swing_reset(C.byref(s))
    assert bytes(s) == bytes(C.sizeof(SwingState))


def test_torque_opposes_rate_in_both_axes(lib):
    p, s = default_params(lib), SwingState()
    lib.swing_reset(C.byref(s))
    inp = SwingInput(roll_rate_rad_s=-0.5, pitch_rate_rad_s=0.5)
    lib.swing_update(C.byref(s), C.byref(p), C.byref(inp), DT)
    assert s.pitch_torque_nm < 0.0   # nose rising: push nose down
    assert s.roll_torque_nm > 0.0    # rolling left: push right side down (returned, not actuated)


@pytest.mark.parametrize("rate,expected_nm", [
    (0.01, 0.0),                     # inside the deadband: nothing
    (0.02, 0.0),                     # at its edge: still nothing (continuous)
    (0.12, -0.012 * 0.10),           # outside: gain times the excess over the band
    (-0.52, 0.012 * 0.50),           # negative rate, positive torque
    (5.0, -0.015),                   # beyond the limit: SWG_PITCH_MAX
])
def test_deadband_and_limit(lib, rate, expected_nm):
    p, s = default_params(lib), SwingState()
    p.washout_s = 0.0  # isolate the static map
    lib.swing_reset(C.byref(s))
    out = lib.swing_update(C.byref(s), C.byref(p), C.byref(SwingInput(pitch_rate_rad_s=rate)), DT)
    assert out == pytest.approx(expected_nm, abs=1e-7)
    assert s.limited == (rate == 5.0)


@pytest.mark.parametrize("washout_s,cmd_known,fights", [
    (4.0, False, False),  # the washout forgets a held rate within seconds
    (0.0, True, False),   # the controller says it is commanding that rate: never fought
    (0.0, False, True),   # neither: a pure rate damper fights the manoeuvre for ever
])
def test_slow_commanded_pitch_change_is_not_fought(lib, washout_s, cmd_known, fights):
    p, s = default_params(lib), SwingState()
    p.washout_s = washout_s
    lib.swing_reset(C.byref(s))
    ramp = 0.05  # [rad/s] nose coming up slowly on command
    inp = SwingInput(pitch_rate_rad_s=ramp, pitch_rate_cmd_rad_s=ramp if cmd_known else 0.0)
    for _ in range(round(10.0 / DT)):
        out = lib.swing_update(C.byref(s), C.byref(p), C.byref(inp), DT)
    assert (abs(out) > 1e-4) == fights


def test_washout_barely_changes_the_swing_rate(lib):
    # At the swing frequency (2.6 rad/s) the 4 s washout passes ~99.6 % of the rate.
    p, s = default_params(lib), SwingState()
    p.deadband_rad_s = 0.0
    lib.swing_reset(C.byref(s))
    wn = math.sqrt(K_NM_RAD / I_KG_M2)
    outs = []
    for k in range(round(30.0 / DT)):
        rate = 0.3 * math.sin(wn * k * DT)
        outs.append(lib.swing_update(C.byref(s), C.byref(p),
                                     C.byref(SwingInput(pitch_rate_rad_s=rate)), DT))
    amplitude = max(abs(x) for x in outs[-500:])
    assert amplitude == pytest.approx(p.pitch_kd * 0.3, rel=0.02)


@pytest.mark.parametrize("field,dt", [
    ("pitch_rate_rad_s", DT),      # NaN pitch rate
    ("roll_rate_cmd_rad_s", DT),   # NaN command
    (None, 0.0),                   # zero dt
])
def test_bad_input_outputs_zero(lib, field, dt):
    p, s = default_params(lib), SwingState()
    lib.swing_reset(C.byref(s))
    lib.swing_update(C.byref(s), C.byref(p), C.byref(SwingInput(pitch_rate_rad_s=1.0)), DT)
    inp = SwingInput(pitch_rate_rad_s=1.0, roll_rate_rad_s=1.0)
    if field:
        setattr(inp, field, math.nan)
    assert lib.swing_update(C.byref(s), C.byref(p), C.byref(inp), dt) == 0.0
    assert s.pitch_torque_nm == 0.0 and s.roll_torque_nm == 0.0
