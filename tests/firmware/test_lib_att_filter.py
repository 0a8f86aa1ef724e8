"""Attitude filter (firmware/lib/att_filter.c) through ctypes: convergence from a wrong initial
guess and under gyro bias, accelerometer gating, health, rest calibration, vertical acceleration."""

from __future__ import annotations

import ctypes as C
import math

import pytest

from .test_lib_layout import (
    AttInput,
    AttParams,
    AttState,
    GyroCal,
    GyroCalParams,
    accel_at_rest,
    bind,
    params_toml,
)

DT = 0.01


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def default_params() -> AttParams:
    t = params_toml()
    return AttParams(kp=t["ATT_KP"], ki=t["ATT_KI"], acc_tol_m_s2=t["ATT_ACC_TOL"],
                     bias_max_rad_s=t["ATT_BIAS_MAX"], acc_timeout_s=t["ATT_ACC_TIMEOUT"])


def run(lib, s, p, gyro, accel, seconds):
    inp = AttInput((C.c_float * 3)(*gyro), (C.c_float * 3)(*accel))
    for _ in range(round(seconds / DT)):
        assert lib.att_filter_update(C.byref(s), C.byref(p), C.byref(inp), DT)


@pytest.mark.parametrize("true_rp,guess_rp", [
    ((0.0, 0.0), (0.5, 0.0)),     # level blimp, filter believes 0.5 rad of roll
    ((0.0, 0.3), (0.0, -0.2)),    # nose up 0.3 rad, guessed nose down
    ((-0.2, 0.2), (0.3, -0.3)),   # both axes wrong, opposite signs
    ((0.35, -0.35), (0.0, 0.0)),  # large tilt, guessed level
])
def test_converges_from_wrong_initial_guess(lib, true_rp, guess_rp):
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_init(C.byref(s), guess_rp[0], guess_rp[1], 0.0)
    run(lib, s, p, (0.0, 0.0, 0.0), accel_at_rest(*true_rp), 8.0)
    assert s.roll_rad == pytest.approx(true_rp[0], abs=5e-3)
    assert s.pitch_rad == pytest.approx(true_rp[1], abs=5e-3)
    assert lib.att_filter_health(C.byref(s), C.byref(p)) == 0x01


@pytest.mark.parametrize("true_rp,wrong_rp", [
    ((0.0, 0.0), (0.3, 0.0)),    # level, the estimate knocked 0.3 rad off in roll
    ((0.1, -0.2), (-0.1, 0.1)),  # tilted, both axes off
])
def test_recovers_from_a_wrong_attitude_in_flight(lib, true_rp, wrong_rp):
    # Mid-flight (no settling phase): the normal gains bring it back, and the large error is not
    # learnt as bias.
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_init(C.byref(s), wrong_rp[0], wrong_rp[1], 0.0)
    s.settle_s = 0.0
    run(lib, s, p, (0.0, 0.0, 0.0), accel_at_rest(*true_rp), 30.0)
    assert s.roll_rad == pytest.approx(true_rp[0], abs=5e-3)
    assert s.pitch_rad == pytest.approx(true_rp[1], abs=5e-3)
    assert max(abs(b) for b in s.bias_rad_s) < 5e-3


@pytest.mark.parametrize("bias,attitude", [
    ((0.02, -0.015, 0.0), (0.0, 0.0)),    # roll/pitch gyro bias, level
    ((-0.03, 0.03, 0.01), (0.1, -0.15)),  # all three axes biased, tilted
])
def test_estimates_gyro_bias_and_holds_attitude(lib, bias, attitude):
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    run(lib, s, p, bias, accel_at_rest(*attitude), 150.0)
    assert s.roll_rad == pytest.approx(attitude[0], abs=3e-3)
    assert s.pitch_rad == pytest.approx(attitude[1], abs=3e-3)
    # The components perpendicular to gravity are observable and converge.
    roll, pitch = attitude
    down = (-math.sin(pitch), math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch))
    err = [s.bias_rad_s[i] - bias[i] for i in range(3)]
    along = sum(e * d for e, d in zip(err, down, strict=True))
    perp = [e - along * d for e, d in zip(err, down, strict=True)]
    assert max(abs(x) for x in perp) < 1e-3
    assert abs(s.rate_rad_s[0] - (bias[0] - s.bias_rad_s[0])) < 1e-6


def test_yaw_is_integrated_gyro_without_accel_correction(lib):
    # A yaw rate about the (level) z axis is invisible to the accelerometer: yaw integrates it.
    s, p = AttState(), default_params()
    p.ki = 0.0
    lib.att_filter_reset(C.byref(s))
    run(lib, s, p, (0.0, 0.0, 0.1), accel_at_rest(0.0, 0.0), 5.0)
    assert s.yaw_rad == pytest.approx(0.5, abs=2e-3)
    assert s.roll_rad == pytest.approx(0.0, abs=1e-4)


def test_first_good_accel_sample_initialises(lib):
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    assert not s.initialised
    assert lib.att_filter_health(C.byref(s), C.byref(p)) == 0
    run(lib, s, p, (0.0, 0.0, 0.0), accel_at_rest(0.2, -0.1), DT)
    assert s.initialised
    assert (s.roll_rad, s.pitch_rad) == pytest.approx((0.2, -0.1), abs=1e-5)


@pytest.mark.parametrize("accel", [
    (0.0, 0.0, -2.0 * 9.80665),  # 2 g: a bump, not gravity
    (0.0, 0.0, -0.3 * 9.80665),  # falling
    (5.0, 0.0, -9.80665),        # hard forward acceleration, |f| = 1.1 g
])
def test_accel_far_from_g_is_not_used(lib, accel):
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_init(C.byref(s), 0.1, 0.1, 0.0)
    run(lib, s, p, (0.0, 0.0, 0.0), accel, 2.0)
    assert not s.acc_used
    # The attitude was left alone and health lapsed after ATT_ACC_TIMEOUT.
    assert (s.roll_rad, s.pitch_rad) == pytest.approx((0.1, 0.1), abs=1e-5)
    assert lib.att_filter_health(C.byref(s), C.byref(p)) == 0


@pytest.mark.parametrize("gyro,accel,dt", [
    ((math.nan, 0.0, 0.0), (0.0, 0.0, -9.8), DT),  # NaN gyro
    ((0.0, 0.0, 0.0), (0.0, math.inf, -9.8), DT),  # Inf accel
    ((0.0, 0.0, 0.0), (0.0, 0.0, -9.8), 0.0),      # zero dt
    ((0.0, 0.0, 0.0), (0.0, 0.0, -9.8), -0.01),    # negative dt
    ((0.0, 0.0, 0.0), (0.0, 0.0, -9.8), math.nan), # NaN dt
])
def test_bad_input_is_refused_state_unchanged(lib, gyro, accel, dt):
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_init(C.byref(s), 0.1, 0.2, 0.3)
    before = bytes(s)
    inp = AttInput((C.c_float * 3)(*gyro), (C.c_float * 3)(*accel))
    assert not lib.att_filter_update(C.byref(s), C.byref(p), C.byref(inp), dt)
    assert s.rejected_inputs == 1
    s.rejected_inputs = 0
    assert bytes(s) == before


def cal_params() -> GyroCalParams:
    t = params_toml()
    return GyroCalParams(samples_needed=t["ATT_CAL_SAMPLES"], gyro_tol_rad_s=t["ATT_CAL_GYR_TOL"],
                         acc_tol_m_s2=t["ATT_CAL_ACC_TOL"])


def test_gyro_calibration_at_rest_gives_mean_bias(lib):
    c, cp = GyroCal(), cal_params()
    lib.att_gyro_cal_reset(C.byref(c))
    out = (C.c_float * 3)()
    bias = (0.01, -0.02, 0.005)
    results = []
    for k in range(cp.samples_needed):
        wobble = 0.001 * (1 if k % 2 else -1)  # sensor noise, zero mean
        inp = AttInput((C.c_float * 3)(*(b + wobble for b in bias)),
                       (C.c_float * 3)(*accel_at_rest(0.05, 0.0)))
        results.append(lib.att_gyro_cal_add(C.byref(c), C.byref(cp), C.byref(inp), out))
    assert results[:-1] == [0] * (cp.samples_needed - 1)  # RUNNING
    assert results[-1] == 1  # DONE
    assert list(out) == pytest.approx(bias, abs=1e-6)
    # Installing it: the filter's rates are then bias-free.
    s, p = AttState(), default_params()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_set_bias(C.byref(s), C.byref(p), out)
    run(lib, s, p, bias, accel_at_rest(0.0, 0.0), 0.1)
    assert list(s.rate_rad_s) == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


@pytest.mark.parametrize("gyro,accel", [
    ((0.2, 0.0, 0.0), accel_at_rest(0.0, 0.0)),  # someone turned it
    ((0.0, 0.0, 0.0), accel_at_rest(0.3, 0.0)),  # someone tilted it
    ((0.0, math.nan, 0.0), accel_at_rest(0.0, 0.0)),  # broken sample
])
def test_gyro_calibration_fails_when_moved(lib, gyro, accel):
    c, cp = GyroCal(), cal_params()
    lib.att_gyro_cal_reset(C.byref(c))
    out = (C.c_float * 3)()
    still = AttInput((C.c_float * 3)(0.0, 0.0, 0.0), (C.c_float * 3)(*accel_at_rest(0.0, 0.0)))
    assert lib.att_gyro_cal_add(C.byref(c), C.byref(cp), C.byref(still), out) == 0
    moved = AttInput((C.c_float * 3)(*gyro), (C.c_float * 3)(*accel))
    assert lib.att_gyro_cal_add(C.byref(c), C.byref(cp), C.byref(moved), out) == 2
    for _ in range(cp.samples_needed):  # stays failed until reset
        assert lib.att_gyro_cal_add(C.byref(c), C.byref(cp), C.byref(still), out) == 2


@pytest.mark.parametrize("roll,pitch,extra_up,expected", [
    (0.0, 0.0, 0.0, 0.0),      # level at rest
    (0.3, -0.2, 0.0, 0.0),     # tilted at rest: still no vertical acceleration
    (0.0, 0.0, 1.0, 1.0),      # level, accelerating up at 1 m/s^2
    (0.0, 0.4, -0.5, -0.5),    # nose up, accelerating down
])
def test_vertical_acceleration_removes_gravity_and_tilt(lib, roll, pitch, extra_up, expected):
    s = AttState()
    lib.att_filter_reset(C.byref(s))
    lib.att_filter_init(C.byref(s), roll, pitch, 0.7)
    # Accelerating up by a: specific force (0, 0, -(g + a)) in NED, seen from the body.
    scale = (9.80665 + extra_up) / 9.80665
    f = (C.c_float * 3)(*(scale * v for v in accel_at_rest(roll, pitch)))
    assert lib.att_filter_accel_up_m_s2(C.byref(s), f) == pytest.approx(expected, abs=1e-4)
