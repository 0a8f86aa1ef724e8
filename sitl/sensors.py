"""Simulated sensors of N blimps, stacked: IMU (gyro + specific force at its mounting point, white
noise and a turn-on bias per seed, fixed rate), laser altimeter (range along the tilted body +z
axis = height / cos(tilt), hal/altimeter.h; noise growing with range; invalid outside its range or
when the beam misses the floor) and battery (open-circuit voltage by state of charge minus the
internal-resistance drop of the rotor current). Each draws from its own seeded generator.
"""

from __future__ import annotations

import numpy as np

from sitl.airframe import Airframes
from sitl.params import AltimeterParams, BatteryParams, ImuParams


class Imu:
    def __init__(self, params: ImuParams, n: int, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.gyro_bias = rng.normal(0.0, params.gyro_bias_rad_s, (n, 3))
        self.accel_bias = rng.normal(0.0, params.accel_bias_m_s2, (n, 3))
        self.period_us = int(round(1e6 / params.rate_hz))

    def sample(self, af: Airframes) -> tuple[np.ndarray, np.ndarray]:
        """(gyro [rad/s], specific force [m/s^2]), each (N, 3) body FRD, with noise and bias."""
        p = self.params
        n = af.n
        gyro = af.w + self.gyro_bias + self.rng.normal(0.0, p.gyro_noise_rad_s, (n, 3))
        accel = (af.specific_force_at(p.position_m) + self.accel_bias
                 + self.rng.normal(0.0, p.accel_noise_m_s2, (n, 3)))
        return gyro, accel


class Altimeter:
    def __init__(self, params: AltimeterParams, n: int, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.period_us = int(round(1e6 / params.rate_hz))
        # fault hook (issue 10 fault tests): where finite, that blimp's altimeter is stuck and
        # reports this range [m], valid, whatever the truth; NaN: working
        self.stuck_range_m = np.full(n, np.nan)

    def true_range_m(self, af: Airframes) -> np.ndarray:
        """(N,) exact range along body +z from the sensor to the floor (inf if it looks up)."""
        pos = af.point_world(self.params.position_m)
        height = -pos[:, 2]
        cos_tilt = af.rot[:, 2, 2]          # world-down component of body +z
        # (the divisor is at least 1e-6: no division by zero to silence)
        return np.where(cos_tilt > 1e-6, height / np.maximum(cos_tilt, 1e-6), np.inf)

    def sample(self, af: Airframes) -> tuple[np.ndarray, np.ndarray]:
        """(range [m], valid) each (N,): noisy range; invalid when outside the sensor's range."""
        p = self.params
        true = self.true_range_m(af)
        finite = np.where(np.isfinite(true), true, p.range_max_m * 2)
        # np.clip's value, without its Python wrapper
        sigma = p.noise_m + p.noise_per_m * np.minimum(np.maximum(finite, 0.0), p.range_max_m)
        meas = finite + self.rng.normal(0.0, 1.0, af.n) * sigma
        valid = (finite >= p.range_min_m) & (finite <= p.range_max_m)
        stuck = np.isfinite(self.stuck_range_m)
        if stuck.any():
            meas = np.where(stuck, self.stuck_range_m, meas)
            valid = valid | stuck
        return np.where(valid, meas, 0.0), valid


class Battery:
    def __init__(self, params: BatteryParams, n: int, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.soc = np.full(n, params.initial_soc)
        self.current_a = np.zeros(n)
        self.period_us = int(round(1e6 / params.rate_hz))
        table = np.array(params.ocv_table)
        self._soc_pts, self._ocv_pts = table[:, 0], table[:, 1]

    def step(self, af: Airframes, dt_s: float) -> None:
        p = self.params
        load = np.sum(np.abs(af.rotor_state) ** 1.5, axis=1)
        self.current_a = p.idle_current_a + p.rotor_current_a * load
        self.soc = np.maximum(self.soc - self.current_a * dt_s / (3600.0 * p.capacity_ah), 0.0)

    def voltage_v(self) -> np.ndarray:
        """(N,) exact terminal voltage."""
        ocv = np.interp(self.soc, self._soc_pts, self._ocv_pts)
        return ocv - self.current_a * self.params.internal_resistance_ohm

    def sample(self) -> np.ndarray:
        return self.voltage_v() + self.rng.normal(0.0, self.params.noise_v, self.soc.shape)
