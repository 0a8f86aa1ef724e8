"""ctypes mirrors of the firmware/lib structs (used by every test_lib_* module), the guard against
layout drift (each struct's size as the C library reports it), and the check that the C default
functions agree with firmware/params.toml."""

from __future__ import annotations

import ctypes as C
import math
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
F = C.c_float
F3 = C.c_float * 3
G = 9.80665


class AttParams(C.Structure):
    _fields_ = [("kp", F), ("ki", F), ("acc_tol_m_s2", F), ("bias_max_rad_s", F),
                ("acc_timeout_s", F)]


class AttInput(C.Structure):
    _fields_ = [("gyro_rad_s", F3), ("accel_m_s2", F3)]


class AttState(C.Structure):
    _fields_ = [("q", F * 4), ("bias_rad_s", F3), ("roll_rad", F), ("pitch_rad", F),
                ("yaw_rad", F), ("rate_rad_s", F3), ("since_acc_s", F), ("settle_s", F),
                ("rejected_inputs", C.c_uint32), ("initialised", C.c_bool),
                ("acc_used", C.c_bool)]


class GyroCalParams(C.Structure):
    _fields_ = [("samples_needed", C.c_uint32), ("gyro_tol_rad_s", F), ("acc_tol_m_s2", F)]


class GyroCal(C.Structure):
    _fields_ = [("sum_rad_s", F3), ("first_gyro_rad_s", F3), ("first_acc_m_s2", F3),
                ("count", C.c_uint32), ("moved", C.c_bool)]


class AltParams(C.Structure):
    _fields_ = [(n, F) for n in (
        "range_min_m", "range_max_m", "tilt_max_rad", "range_noise_m", "acc_noise", "bias_noise",
        "bias_max_m_s2", "gate_sigma", "timeout_s", "reject_reset_s", "stuck_time_s",
        "stuck_move_m", "stuck_eps_m")]


class AltRange(C.Structure):
    _fields_ = [("range_m", F), ("roll_rad", F), ("pitch_rad", F), ("valid", C.c_bool)]


class AltInput(C.Structure):
    _fields_ = [("accel_up_m_s2", F), ("has_range", C.c_bool), ("range", AltRange)]


class AltState(C.Structure):
    _fields_ = [("x", F3), ("P", F3 * 3)] + [(n, F) for n in (
        "since_accept_s", "rejected_run_s", "last_range_m", "same_range_s", "stuck_vel_m_s",
        "stuck_disp_m", "stuck_bias_m_s2", "stuck_h0_m", "innovation_m", "meas_height_m")] + [
        (n, C.c_uint32) for n in ("accepted", "rejected", "out_of_range", "stuck_count",
                                  "resets", "rejected_inputs")] + [
        (n, C.c_bool) for n in ("initialised", "last_out_of_range", "last_rejected", "stuck",
                                "has_last_range")]


class PidParams(C.Structure):
    _fields_ = [(n, F) for n in ("kp", "ki", "kd", "d_tau_s", "i_max", "out_min", "out_max")]


class PidInput(C.Structure):
    _fields_ = [("setpoint", F), ("measurement", F), ("measurement_rate", F),
                ("feedforward", F), ("has_rate", C.c_bool)]


class PidState(C.Structure):
    _fields_ = [(n, F) for n in ("integral", "prev_meas", "d_filt", "out", "p_term", "i_term",
                                 "d_term")] + [("has_prev", C.c_bool), ("saturated", C.c_bool)]


class SwingParams(C.Structure):
    _fields_ = [(n, F) for n in ("pitch_kd", "roll_kd", "deadband_rad_s", "washout_s",
                                 "pitch_max_nm", "roll_max_nm")]


class SwingInput(C.Structure):
    _fields_ = [(n, F) for n in ("roll_rate_rad_s", "pitch_rate_rad_s", "roll_rate_cmd_rad_s",
                                 "pitch_rate_cmd_rad_s")]


class SwingState(C.Structure):
    _fields_ = [(n, F) for n in ("hp_roll_rad_s", "hp_pitch_rad_s", "prev_roll_rad_s",
                                 "prev_pitch_rad_s", "roll_torque_nm", "pitch_torque_nm")] + [
        ("limited", C.c_bool)]


F4 = C.c_float * 4


class MixerParams(C.Structure):
    _fields_ = [("m", F4 * 4), ("out_min", F4), ("out_max", F4)]


class MixerStatus(C.Structure):
    _fields_ = [("scale", F4), ("delivered", F4), ("saturated", C.c_uint8),
                ("nonfinite", C.c_uint8)]


class MixerGeometry(C.Structure):
    _fields_ = [(n, F) for n in ("yaw_arm_m", "pitch_arm_front_m", "pitch_arm_rear_m",
                                 "horiz_z_m", "max_thrust_n")]


# (C size function, ctypes mirror)
LAYOUTS = [
    ("att_filter_sizeof_state", AttState), ("att_filter_sizeof_params", AttParams),
    ("att_filter_sizeof_input", AttInput), ("att_gyro_cal_sizeof", GyroCal),
    ("alt_kf_sizeof_state", AltState), ("alt_kf_sizeof_params", AltParams),
    ("alt_kf_sizeof_input", AltInput),
    ("pid_sizeof_state", PidState), ("pid_sizeof_params", PidParams),
    ("pid_sizeof_input", PidInput),
    ("swing_sizeof_state", SwingState), ("swing_sizeof_params", SwingParams),
    ("swing_sizeof_input", SwingInput),
    ("mixer_sizeof_params", MixerParams), ("mixer_sizeof_status", MixerStatus),
    ("mixer_sizeof_geometry", MixerGeometry),
]

_BOUND: set[int] = set()


def bind(lib: C.CDLL) -> C.CDLL:
    """Declare the prototypes of every firmware/lib function used by the tests (once per lib)."""
    if id(lib) in _BOUND:
        return lib
    P = C.POINTER
    protos = {
        "att_filter_reset": (None, [P(AttState)]),
        "att_filter_init": (None, [P(AttState), F, F, F]),
        "att_filter_update": (C.c_bool, [P(AttState), P(AttParams), P(AttInput), F]),
        "att_filter_health": (C.c_uint8, [P(AttState), P(AttParams)]),
        "att_filter_accel_up_m_s2": (F, [P(AttState), F3]),
        "att_filter_set_bias": (None, [P(AttState), P(AttParams), F3]),
        "att_gyro_cal_reset": (None, [P(GyroCal)]),
        "att_gyro_cal_add": (C.c_int, [P(GyroCal), P(GyroCalParams), P(AttInput), F3]),
        "alt_kf_reset": (None, [P(AltState)]),
        "alt_kf_predict": (C.c_bool, [P(AltState), P(AltParams), F, F]),
        "alt_kf_update_range": (C.c_int, [P(AltState), P(AltParams), P(AltRange)]),
        "alt_kf_update": (C.c_int, [P(AltState), P(AltParams), P(AltInput), F]),
        "alt_kf_health": (C.c_uint8, [P(AltState), P(AltParams)]),
        "pid_reset": (None, [P(PidState)]),
        "pid_update": (F, [P(PidState), P(PidParams), P(PidInput), F]),
        "pid_params_pitch_default": (None, [P(PidParams)]),
        "pid_params_height_default": (None, [P(PidParams)]),
        "swing_reset": (None, [P(SwingState)]),
        "swing_update": (F, [P(SwingState), P(SwingParams), P(SwingInput), F]),
        "swing_params_default": (None, [P(SwingParams)]),
        "mixer_apply": (None, [P(MixerParams), F4, F4, P(MixerStatus)]),
        "mixer_geometry_default": (None, [P(MixerGeometry)]),
        "mixer_params_from_geometry": (C.c_int, [P(MixerParams), P(MixerGeometry)]),
        "mixer_params_default": (None, [P(MixerParams)]),
    }
    for name, (res, args) in protos.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    for name, _ in LAYOUTS:
        getattr(lib, name).restype = C.c_size_t
    _BOUND.add(id(lib))
    return lib


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def params_toml() -> dict[str, float]:
    """name -> default of every entry in firmware/params.toml."""
    with open(REPO / "firmware" / "params.toml", "rb") as f:
        return {p["name"]: p["default"] for p in tomllib.load(f)["param"]}


def accel_at_rest(roll: float, pitch: float) -> tuple[float, float, float]:
    """Specific force read by a still IMU at this attitude, body FRD: R^T (0, 0, -g)."""
    return (G * math.sin(pitch), -G * math.sin(roll) * math.cos(pitch),
            -G * math.cos(roll) * math.cos(pitch))


@pytest.mark.parametrize("size_fn,mirror", LAYOUTS, ids=[name for name, _ in LAYOUTS])
def test_ctypes_mirror_matches_c_layout(lib, size_fn, mirror):
    # Each mirror has exactly the size the C compiler gives the struct.
    assert getattr(lib, size_fn)() == C.sizeof(mirror)


def test_c_defaults_match_params_table(lib):
    table = params_toml()
    pit, hgt = PidParams(), PidParams()
    lib.pid_params_pitch_default(C.byref(pit))
    lib.pid_params_height_default(C.byref(hgt))
    swg = SwingParams()
    lib.swing_params_default(C.byref(swg))
    mix = MixerParams()
    lib.mixer_params_default(C.byref(mix))
    cases = [
        # onboard pitch loop
        ("PIT_KP", pit.kp), ("PIT_KI", pit.ki), ("PIT_KD", pit.kd), ("PIT_I_MAX", pit.i_max),
        ("PIT_OUT_MAX", pit.out_max),
        # height loop (paper eq. 7)
        ("HGT_KP", hgt.kp), ("HGT_KI", hgt.ki), ("HGT_KD", hgt.kd), ("HGT_I_MAX", hgt.i_max),
        ("HGT_OUT_MAX", hgt.out_max),
        # swing reducer
        ("SWG_PITCH_KD", swg.pitch_kd), ("SWG_ROLL_KD", swg.roll_kd),
        ("SWG_DEADBAND", swg.deadband_rad_s), ("SWG_WASHOUT", swg.washout_s),
        ("SWG_PITCH_MAX", swg.pitch_max_nm), ("SWG_ROLL_MAX", swg.roll_max_nm),
        # mixer limits
        ("MIX_OUT_MIN", mix.out_min[0]), ("MIX_OUT_MAX", mix.out_max[0]),
    ]
    rotors = ("LEFT", "RIGHT", "FRONT", "REAR")
    axes = ("FX", "FZ", "YAW", "PITCH")
    cases += [(f"MIX_{r}_{a}", mix.m[i][j]) for i, r in enumerate(rotors)
              for j, a in enumerate(axes)]
    for name, value in cases:
        assert table[name] == pytest.approx(value, rel=1e-4, abs=1e-6), name
    assert pit.out_min == -pit.out_max and hgt.out_min == -hgt.out_max


def test_health_bits_match_dialect(dialect):
    # The lib's health bits (att_filter.h, alt_kf.h) are the dialect's BLIMP_ESTIMATOR_HEALTH.
    header = {}
    for name in ("att_filter.h", "alt_kf.h"):
        for line in (REPO / "firmware" / "lib" / name).read_text().splitlines():
            if line.startswith("#define") and "_HEALTH_" in line:
                _, macro, value = line.split()[:3]
                header[macro] = int(value.rstrip("u"), 16)
    assert header == {
        "ATT_FILTER_HEALTH_OK": dialect.BLIMP_ESTIMATOR_ATTITUDE_OK,
        "ALT_KF_HEALTH_HEIGHT_OK": dialect.BLIMP_ESTIMATOR_HEIGHT_OK,
        "ALT_KF_HEALTH_OUT_OF_RANGE": dialect.BLIMP_ESTIMATOR_ALTIMETER_OUT_OF_RANGE,
        "ALT_KF_HEALTH_REJECTED": dialect.BLIMP_ESTIMATOR_ALTIMETER_REJECTED,
        "ALT_KF_HEALTH_STUCK": dialect.BLIMP_ESTIMATOR_ALTIMETER_STUCK,
    }
