"""Altitude Kalman filter (firmware/lib/alt_kf.c) through ctypes: convergence, outlier rejection,
tilt compensation, dropout ride-through, out-of-range readings, stuck sensor, re-initialisation,
health bits. The truth is simulated here: a height profile, an accelerometer with bias and noise,
a laser altimeter at 50 Hz along the tilted body z."""

from __future__ import annotations

import ctypes as C
import math
import random
from dataclasses import dataclass

import pytest

from .test_lib_layout import AltInput, AltParams, AltRange, AltState, bind, params_toml

DT = 0.01          # [s] filter rate 100 Hz
RANGE_EVERY = 2    # altimeter at 50 Hz
HEIGHT_OK, OUT_OF_RANGE, REJECTED, STUCK = 0x02, 0x04, 0x08, 0x10
ACCEPTED, INITIALISED, R_OUT_OF_RANGE, R_REJECTED, R_STUCK = 0, 1, 2, 3, 4


@pytest.fixture
def lib(fwlib):
    return bind(fwlib)


def default_params() -> AltParams:
    t = params_toml()
    names = {
        "range_min_m": "ALT_RNG_MIN", "range_max_m": "ALT_RNG_MAX", "tilt_max_rad": "ALT_TILT_MAX",
        "range_noise_m": "ALT_RNG_NOISE", "acc_noise": "ALT_ACC_NOISE",
        "bias_noise": "ALT_BIAS_NOISE", "bias_max_m_s2": "ALT_BIAS_MAX", "gate_sigma": "ALT_GATE",
        "timeout_s": "ALT_TIMEOUT", "reject_reset_s": "ALT_REJ_RESET",
        "stuck_time_s": "ALT_STUCK_TIME", "stuck_move_m": "ALT_STUCK_MOVE",
        "stuck_eps_m": "ALT_STUCK_EPS",
    }
    return AltParams(**{field: t[name] for field, name in names.items()})


@dataclass
class Sim:
    """Truth + sensors. height(t) = h0 + amp sin(w t) + climb t."""
    lib: C.CDLL
    h0: float = 1.5
    amp: float = 0.3
    w: float = 0.5
    climb: float = 0.0
    accel_bias: float = 0.0
    accel_noise: float = 0.02
    range_noise: float = 0.005
    roll: float = 0.0
    pitch: float = 0.0
    seed: int = 1

    def __post_init__(self):
        self.rng = random.Random(self.seed)
        self.s = AltState()
        self.p = default_params()
        self.lib.alt_kf_reset(C.byref(self.s))
        self.k = 0
        self.results: list[int] = []

    @property
    def t(self) -> float:
        return self.k * DT

    def height(self, t: float | None = None) -> float:
        t = self.t if t is None else t
        return self.h0 + self.amp * math.sin(self.w * t) + self.climb * t

    def climb_rate(self) -> float:
        return self.amp * self.w * math.cos(self.w * self.t) + self.climb

    def accel(self) -> float:
        return (-self.amp * self.w**2 * math.sin(self.w * self.t) + self.accel_bias
                + self.rng.gauss(0.0, self.accel_noise))

    def true_range(self) -> float:
        return self.height() / (math.cos(self.roll) * math.cos(self.pitch))

    def step(self, range_m: float | None = "auto", valid: bool = True) -> int | None:
        """One 10 ms step; a reading every RANGE_EVERY steps unless range_m is None."""
        self.k += 1
        inp = AltInput(accel_up_m_s2=self.accel(), has_range=False)
        if self.k % RANGE_EVERY == 0 and range_m is not None:
            r = self.true_range() + self.rng.gauss(0.0, self.range_noise) \
                if range_m == "auto" else range_m
            inp.has_range = True
            inp.range = AltRange(range_m=r, roll_rad=self.roll, pitch_rad=self.pitch, valid=valid)
        res = self.lib.alt_kf_update(C.byref(self.s), C.byref(self.p), C.byref(inp), DT)
        if inp.has_range:
            self.results.append(res)
            return res
        return None

    def run(self, seconds: float, **kw) -> None:
        for _ in range(round(seconds / DT)):
            self.step(**kw)

    def health(self) -> int:
        return self.lib.alt_kf_health(C.byref(self.s), C.byref(self.p))


@pytest.mark.parametrize("accel_bias,h0", [
    (0.0, 1.5),    # unbiased accelerometer
    (0.25, 1.0),   # accelerometer reads 0.25 m/s^2 too much
    (-0.4, 2.5),   # large negative bias, higher up
])
def test_converges_to_height_climb_rate_and_bias(lib, accel_bias, h0):
    sim = Sim(lib, h0=h0, accel_bias=accel_bias)
    sim.run(40.0)
    assert sim.s.initialised
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.01)
    assert sim.s.x[1] == pytest.approx(sim.climb_rate(), abs=0.02)
    assert sim.s.x[2] == pytest.approx(accel_bias, abs=0.05)
    assert sim.health() == HEIGHT_OK
    assert sim.s.rejected == 0 and sim.s.out_of_range == 0


@pytest.mark.parametrize("spike_m", [
    1.0,    # a reflection far below: reads 1 m long
    -0.6,   # something passed under the sensor
    0.25,   # a smaller glitch, still far outside the gate
])
def test_outlier_is_rejected_and_counted(lib, spike_m):
    sim = Sim(lib)
    sim.run(20.0)
    while sim.k % RANGE_EVERY != RANGE_EVERY - 1:  # next step carries a reading
        sim.step()
    before = sim.s.x[0]
    res = sim.step(range_m=sim.true_range() + spike_m)
    assert res == R_REJECTED
    assert sim.s.rejected == 1
    assert sim.health() & REJECTED
    assert abs(sim.s.x[0] - before) < 0.01  # only the predict moved it
    sim.run(0.1)  # good readings again: accepted, flag cleared
    assert sim.results[-1] == ACCEPTED
    assert sim.health() == HEIGHT_OK
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.02)


@pytest.mark.parametrize("roll,pitch", [
    (0.3, 0.0),     # rolled 17 deg
    (0.0, -0.4),    # pitched nose down 23 deg
    (0.25, 0.35),   # both
])
def test_tilted_blimp_reads_true_height(lib, roll, pitch):
    # The range along the tilted body z is longer than the height; the filter undoes the tilt.
    sim = Sim(lib, h0=2.0, amp=0.0, roll=roll, pitch=pitch, range_noise=0.0, accel_noise=0.0)
    sim.run(5.0)
    assert sim.true_range() > 2.05
    assert sim.s.x[0] == pytest.approx(2.0, abs=1e-3)
    assert sim.s.meas_height_m == pytest.approx(2.0, abs=1e-4)


def test_too_tilted_reading_is_ignored(lib):
    # Beyond ALT_TILT_MAX the beam may hit a wall: ignored as out of range.
    sim = Sim(lib, amp=0.0)
    sim.run(2.0)
    sim.roll = sim.p.tilt_max_rad + 0.1
    sim.run(0.2)
    assert sim.results[-1] == R_OUT_OF_RANGE
    assert sim.health() & OUT_OF_RANGE


def test_rides_through_dropout_and_recovers(lib):
    sim = Sim(lib, climb=0.05, accel_noise=0.005)
    sim.run(30.0)
    p_before = sim.s.P[0][0]
    sim.run(0.4, range_m=None)   # short gap: still healthy
    assert sim.health() == HEIGHT_OK
    sim.run(2.6, range_m=None)   # 3 s without the altimeter
    # The estimate kept following the truth on the accelerometer (far better than holding the
    # last value), health reports the gap and the uncertainty grew.
    moved = abs(sim.height() - sim.height(sim.t - 3.0))
    assert moved > 0.2
    assert abs(sim.s.x[0] - sim.height()) < min(0.1, 0.4 * moved)
    assert not sim.health() & HEIGHT_OK
    assert sim.s.since_accept_s == pytest.approx(3.0, abs=0.03)
    assert sim.s.P[0][0] > 10 * p_before
    sim.run(1.0)                 # readings back
    assert sim.results[-50:] == [ACCEPTED] * 50
    assert sim.health() == HEIGHT_OK
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.01)


@pytest.mark.parametrize("range_m,valid", [
    (1.5, False),      # the sensor itself flags the reading
    (9.0, True),       # beyond ALT_RNG_MAX
    (0.01, True),      # closer than ALT_RNG_MIN
    (math.nan, True),  # garbage from the driver
    (math.inf, True),  # garbage from the driver
])
def test_out_of_range_readings_are_ignored(lib, range_m, valid):
    sim = Sim(lib, amp=0.0)
    sim.run(5.0)
    x_before = list(sim.s.x)
    sim.run(0.1, range_m=range_m, valid=valid)
    assert set(sim.results[-5:]) == {R_OUT_OF_RANGE}
    assert sim.s.out_of_range == 5
    assert sim.health() == HEIGHT_OK | OUT_OF_RANGE  # still recent enough
    assert list(sim.s.x) == pytest.approx(x_before, abs=5e-3)
    sim.run(0.1)
    assert sim.health() == HEIGHT_OK


def test_out_of_range_before_first_reading_does_not_initialise(lib):
    sim = Sim(lib)
    sim.run(1.0, range_m=12.0)
    assert not sim.s.initialised
    assert sim.health() == OUT_OF_RANGE
    sim.run(0.02)
    assert sim.s.initialised and sim.results[-1] == INITIALISED


@pytest.mark.parametrize("climb,h0", [
    (0.2, 1.0),     # climbing at 0.2 m/s when the sensor freezes
    (-0.15, 3.0),   # descending at 0.15 m/s
])
def test_stuck_sensor_is_flagged_while_moving(lib, climb, h0):
    sim = Sim(lib, amp=0.0, climb=climb, h0=h0)
    sim.run(10.0)
    frozen = sim.true_range()
    sim.run(0.8, range_m=frozen)
    assert not sim.s.stuck  # not yet: ALT_STUCK_TIME is 1 s
    sim.run(1.2, range_m=frozen)
    assert sim.s.stuck
    assert sim.health() & STUCK
    assert not sim.health() & HEIGHT_OK
    assert sim.results[-1] == R_STUCK and sim.s.stuck_count > 0
    # Once flagged, the estimate is back on the accelerometer track instead of the frozen value.
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.05)
    assert sim.s.x[1] == pytest.approx(climb, abs=0.05)
    sim.run(0.5)  # the sensor comes back to life
    assert not sim.s.stuck
    assert sim.health() == HEIGHT_OK
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.02)


def test_constant_reading_at_rest_is_not_stuck(lib):
    # A noise-free simulated altimeter on a still blimp repeats itself: that is not a fault.
    sim = Sim(lib, amp=0.0, range_noise=0.0, accel_noise=0.003)
    sim.run(10.0)
    assert not sim.s.stuck
    assert sim.health() == HEIGHT_OK


def test_long_rejection_run_reinitialises_on_the_sensor(lib):
    # The blimp drifts over a 1.5 m high shelf: the range steps down and stays there.
    sim = Sim(lib, amp=0.0, h0=2.5)
    sim.run(10.0)
    sim.h0 -= 1.5
    sim.run(1.0)
    assert sim.results[-1] == R_REJECTED
    assert not sim.health() & HEIGHT_OK
    sim.run(1.0)  # past ALT_REJ_RESET: believe the sensor, keep the climb rate
    assert sim.s.resets == 1
    assert sim.s.x[0] == pytest.approx(sim.height(), abs=0.02)
    assert abs(sim.s.x[1]) < 0.05
    assert sim.health() == HEIGHT_OK


@pytest.mark.parametrize("accel,dt", [
    (math.nan, DT),   # NaN acceleration
    (0.0, 0.0),       # zero dt
    (0.0, 5.0),       # absurd dt (a stalled loop)
])
def test_bad_predict_input_is_refused(lib, accel, dt):
    sim = Sim(lib)
    sim.run(2.0)
    before = bytes(sim.s)
    assert not lib.alt_kf_predict(C.byref(sim.s), C.byref(sim.p), accel, dt)
    assert sim.s.rejected_inputs == 1
    sim.s.rejected_inputs = 0
    assert bytes(sim.s) == before
