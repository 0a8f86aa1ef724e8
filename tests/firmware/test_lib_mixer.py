"""Mixer (firmware/lib/mixer.c) through ctypes: the unsaturated mix is M * wrench, the default
matrix inverts the airframe's physics, saturation keeps the priorities (vertical force, pitch
torque, yaw torque, forward force), NaN/Inf never reaches a rotor, output limits hold."""

from __future__ import annotations

import ctypes as C
import math
import random

import numpy as np
import pytest

from .test_lib_layout import MixerGeometry, MixerParams, MixerStatus, bind

FX, FZ, YAW, PITCH = 0, 1, 2, 3
PRIORITY = (FZ, PITCH, YAW, FX)
F4 = C.c_float * 4


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def default_params(lib, horiz_z_m: float | None = None) -> MixerParams:
    p = MixerParams()
    if horiz_z_m is None:
        lib.mixer_params_default(C.byref(p))
    else:
        g = MixerGeometry()
        lib.mixer_geometry_default(C.byref(g))
        g.horiz_z_m = horiz_z_m
        assert lib.mixer_params_from_geometry(C.byref(p), C.byref(g)) == 0
    return p


def matrix(p: MixerParams) -> np.ndarray:
    return np.array([[p.m[r][j] for j in range(4)] for r in range(4)], dtype=np.float64)


def mix(lib, p, wrench):
    cmd, st = F4(), MixerStatus()
    lib.mixer_apply(C.byref(p), F4(*wrench), cmd, C.byref(st))
    return np.array(list(cmd)), st


def effectiveness(g: MixerGeometry) -> np.ndarray:
    """Physical wrench from rotor thrusts [N] (vertical thrust up positive), body FRD at the CG."""
    d, af, ab, h = g.yaw_arm_m, g.pitch_arm_front_m, g.pitch_arm_rear_m, g.horiz_z_m
    return np.array([
        [1.0, 1.0, 0.0, 0.0],     # Fx = TL + TR
        [0.0, 0.0, -1.0, -1.0],   # Fz (down) = -(TF + TB)
        [d, -d, 0.0, 0.0],        # yaw (nose right) = d (TL - TR): left pushes nose right
        [h, h, af, -ab],          # pitch (nose up): front up, rear down, low thrust line
    ])


@pytest.mark.parametrize("wrench", [
    (0.05, 0.0, 0.0, 0.0),          # gentle forward
    (0.0, -0.05, 0.0, 0.0),         # gentle climb (force up = negative body z)
    (0.02, 0.03, -0.005, 0.008),    # a bit of everything
    (-0.04, 0.0, 0.006, -0.01),     # reversing while turning left-nose... and nose down
    (0.0, 0.0, 0.0, 0.0),           # nothing: all rotors stopped
])
def test_unsaturated_mix_is_matrix_times_wrench(lib, wrench):
    p = default_params(lib)
    cmd, st = mix(lib, p, wrench)
    assert cmd == pytest.approx(matrix(p) @ np.array(wrench), abs=1e-6)
    assert st.saturated == 0 and st.nonfinite == 0
    assert list(st.scale) == [1.0] * 4
    assert list(st.delivered) == pytest.approx(wrench, abs=1e-7)


@pytest.mark.parametrize("horiz_z_m", [
    0.0,    # the default airframe: thrust line through the CG
    0.06,   # horizontal rotors 6 cm below the CG: forward force also pitches, M compensates
])
def test_default_matrix_inverts_airframe_physics(lib, horiz_z_m):
    p = default_params(lib, horiz_z_m)
    g = MixerGeometry()
    lib.mixer_geometry_default(C.byref(g))
    g.horiz_z_m = horiz_z_m
    thrust = matrix(p) * g.max_thrust_n  # [N per unit wrench]
    assert effectiveness(g) @ thrust == pytest.approx(np.eye(4), abs=1e-5)


@pytest.mark.parametrize("horiz_z_m,wrench,full,scaled", [
    # huge forward force: vertical force, pitch and yaw torque untouched, forward force scaled
    (0.0, (10.0, -0.08, 0.005, 0.01), (FZ, PITCH, YAW), (FX,)),
    # the same with the coupled airframe, where forward force also loads the vertical rotors
    (0.06, (10.0, -0.08, 0.005, 0.01), (FZ, PITCH, YAW), (FX,)),
    # huge yaw torque: it saturates the horizontal rotors itself, forward force gets nothing
    (0.0, (0.05, -0.05, 1.0, 0.0), (FZ, PITCH), (YAW, FX)),
    # huge pitch torque (a violent swing): height first, the torque takes what is left
    (0.0, (0.0, -0.1, 0.0, 0.5), (FZ,), (PITCH,)),
    # huge vertical force alone: scaled to what the vertical rotors give, never wrapped
    (0.0, (0.0, -5.0, 0.0, 0.0), (), (FZ,)),
    # everything huge: vertical first; with the vertical rotors full, pitch gets nothing
    (0.06, (5.0, 5.0, 5.0, 5.0), (), (FZ, PITCH, YAW, FX)),
])
def test_saturation_keeps_priorities(lib, horiz_z_m, wrench, full, scaled):
    p = default_params(lib, horiz_z_m)
    cmd, st = mix(lib, p, wrench)
    assert np.all(cmd <= 1.0) and np.all(cmd >= -1.0)
    for j in full:
        assert st.scale[j] == 1.0 and st.delivered[j] == pytest.approx(wrench[j])
    for j in scaled:
        assert st.scale[j] < 1.0 and st.saturated & (1 << j)
        # scaled, not wrapped: same sign, smaller magnitude
        assert 0.0 <= st.delivered[j] / wrench[j] < 1.0
    # What the rotors do is exactly the delivered wrench.
    assert cmd == pytest.approx(matrix(p) @ np.array(list(st.delivered)), abs=1e-5)


def test_huge_vertical_force_is_delivered_at_the_rotor_limit(lib):
    p = default_params(lib)
    cmd, st = mix(lib, p, (0.0, -5.0, 0.0, 0.0))
    assert cmd[2] == pytest.approx(1.0) and cmd[3] == pytest.approx(1.0)
    assert st.delivered[FZ] == pytest.approx(-0.12, rel=1e-5)  # 2 x 0.06 N up


def test_random_wrenches_and_matrices_keep_limits_and_priorities(lib):
    rng = random.Random(7)
    for _ in range(500):
        p = MixerParams()
        for r in range(4):
            for j in range(4):
                p.m[r][j] = rng.uniform(-60.0, 60.0) if rng.random() < 0.7 else 0.0
            p.out_min[r] = rng.choice((-1.0, -0.5, 0.0))
            p.out_max[r] = rng.choice((1.0, 0.8))
        wrench = [rng.uniform(-0.2, 0.2) for _ in range(4)]
        cmd, st = mix(lib, p, wrench)
        lo, hi = np.array(list(p.out_min)), np.array(list(p.out_max))
        assert np.all(cmd >= lo - 1e-6) and np.all(cmd <= hi + 1e-6)
        assert cmd == pytest.approx(matrix(p) @ np.array(list(st.delivered)), abs=1e-4)
        # Every component before the first scaled one (in priority order) is delivered in full.
        for j in PRIORITY:
            if st.scale[j] < 1.0:
                break
            assert st.delivered[j] == pytest.approx(wrench[j])


@pytest.mark.parametrize("wrench,bad", [
    ((math.nan, -0.05, 0.0, 0.0), (FX,)),                  # NaN forward force
    ((0.02, math.inf, 0.0, 0.0), (FZ,)),                   # +Inf vertical force
    ((0.02, -0.05, 0.0, -math.inf), (PITCH,)),             # -Inf pitch torque
    ((math.nan, math.nan, math.nan, math.nan), (FX, FZ, YAW, PITCH)),  # all garbage
])
def test_nonfinite_input_is_zeroed_never_reaches_a_rotor(lib, wrench, bad):
    p = default_params(lib)
    cmd, st = mix(lib, p, wrench)
    assert np.all(np.isfinite(cmd))
    assert st.nonfinite == sum(1 << j for j in bad)
    clean = np.array([0.0 if j in bad else w for j, w in enumerate(wrench)])
    assert cmd == pytest.approx(matrix(p) @ clean, abs=1e-6)


def test_nonfinite_matrix_entry_never_reaches_a_rotor(lib):
    p = default_params(lib)
    p.m[2][FZ] = math.nan
    p.m[0][FX] = math.inf
    cmd, st = mix(lib, p, (0.05, -0.05, 0.002, 0.003))
    assert np.all(np.isfinite(cmd))
    assert st.nonfinite == (1 << FZ) | (1 << FX)


def test_unidirectional_rotors_never_reverse(lib):
    # out_min = 0 (MIX_OUT_MIN for rotors that cannot reverse): a pitch torque that would need
    # reverse thrust is scaled instead, down to nothing when there is no lift to trade.
    p = default_params(lib)
    for r in range(4):
        p.out_min[r] = 0.0
    cmd, st = mix(lib, p, (0.0, 0.0, 0.0, 0.01))
    assert np.all(cmd >= 0.0)
    assert st.delivered[PITCH] == 0.0
    cmd, st = mix(lib, p, (0.0, -0.06, 0.0, 0.01))  # with lift, the torque fits
    assert np.all(cmd >= 0.0) and st.scale[PITCH] == 1.0


def test_status_may_be_null_and_limits_outside_range_are_forced(lib):
    p = default_params(lib)
    p.out_max[0], p.out_min[1] = 7.0, -3.0  # a bad table: still within [-1, 1]
    cmd = F4()
    lib.mixer_apply(C.byref(p), F4(10.0, 0.0, 0.0, 0.0), cmd, None)
    assert max(cmd) <= 1.0 and min(cmd) >= -1.0


@pytest.mark.parametrize("field,value", [
    ("yaw_arm_m", 0.0),           # rotors on the centreline: no yaw authority
    ("pitch_arm_rear_m", -0.1),   # nonsense geometry
    ("max_thrust_n", math.nan),   # nonsense thrust
])
def test_degenerate_geometry_is_refused(lib, field, value):
    g, p = MixerGeometry(), default_params(lib)
    lib.mixer_geometry_default(C.byref(g))
    setattr(g, field, value)
    before = bytes(p)
    assert lib.mixer_params_from_geometry(C.byref(p), C.byref(g)) == -1
    assert bytes(p) == before
