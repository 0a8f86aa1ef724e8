"""Sensor and radio models against their specification (issue 4, tests): IMU noise and bias
statistics, the altimeter's tilt law (range = height / cos(tilt), hal/altimeter.h), its noise and
range limits, the battery's voltage under load, and the radio's bandwidth, latency, loss, order
and buffer limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.airframe import Airframes
from sitl.frames import GRAVITY_M_S2, euler_to_quat
from sitl.params import (
    RADIO_PRESETS,
    AirframeParams,
    AltimeterParams,
    BatteryParams,
    ImuParams,
    RadioParams,
)
from sitl.radio import Channel
from sitl.sensors import Altimeter, Battery, Imu

SAMPLES = 4000


def still_airframes(n=1, height_m=1.0, roll=0.0, pitch=0.0):
    af = Airframes(AirframeParams(), n)
    af.p[:, 2] = -height_m
    af.q[:] = euler_to_quat(roll, pitch, 0.0)
    af.sync()
    return af


def test_imu_noise_and_bias_statistics():
    params = ImuParams()
    imu = Imu(params, 3, np.random.default_rng(7))
    af = still_airframes(3)
    gyro, accel = zip(*(imu.sample(af) for _ in range(SAMPLES)), strict=True)
    gyro, accel = np.array(gyro), np.array(accel)          # (S, N, 3)
    # Spread is the white noise; sample std is within 5 % of sigma for 4000 samples (3.4 sigma).
    assert np.all(np.abs(gyro.std(axis=0) / params.gyro_noise_rad_s - 1) < 0.05)
    assert np.all(np.abs(accel.std(axis=0) / params.accel_noise_m_s2 - 1) < 0.05)
    # The mean is the turn-on bias (plus gravity on z for the accelerometer at rest, level).
    tol_g = 4 * params.gyro_noise_rad_s / math.sqrt(SAMPLES)
    assert np.all(np.abs(gyro.mean(axis=0) - imu.gyro_bias) < tol_g)
    expected = imu.accel_bias + np.array([0.0, 0.0, -GRAVITY_M_S2])
    tol_a = 4 * params.accel_noise_m_s2 / math.sqrt(SAMPLES)
    assert np.all(np.abs(accel.mean(axis=0) - expected) < tol_a)
    # Biases differ between blimps and are of the configured size.
    assert np.unique(np.round(imu.gyro_bias, 9)).size == 9
    assert np.abs(imu.gyro_bias).max() < 5 * params.gyro_bias_rad_s


@pytest.mark.parametrize("roll,pitch", [
    (0.0, 0.0),    # level: range = height
    (0.3, 0.0),    # rolled: longer slant range
    (0.0, -0.25),  # pitched nose down
    (0.2, 0.2),    # both
])
def test_altimeter_reads_along_tilted_body_axis(roll, pitch):
    params = AltimeterParams()
    alt = Altimeter(params, 1, np.random.default_rng(3))
    af = still_airframes(height_m=1.5, roll=roll, pitch=pitch)
    samples = np.array([alt.sample(af)[0][0] for _ in range(SAMPLES)])
    sensor_height = -af.point_world(params.position_m)[0, 2]
    expected = sensor_height / (math.cos(roll) * math.cos(pitch))
    sigma = params.noise_m + params.noise_per_m * expected
    assert abs(samples.mean() - expected) < 4 * sigma / math.sqrt(SAMPLES)
    assert abs(samples.std() / sigma - 1) < 0.05


@pytest.mark.parametrize("height_m,valid", [
    (1.0, True),     # in range
    (0.27, False),   # sensor 1 cm above the floor: under the 4 cm minimum
    (4.5, False),    # beyond the 4 m maximum
])
def test_altimeter_flags_out_of_range(height_m, valid):
    alt = Altimeter(AltimeterParams(), 1, np.random.default_rng(3))
    _, ok = alt.sample(still_airframes(height_m=height_m))
    assert bool(ok[0]) is valid


def test_battery_voltage_drops_under_load_and_with_charge():
    p = BatteryParams()
    bat = Battery(p, 2, np.random.default_rng(1))
    af = still_airframes(2)
    af.rotor_state[1] = 1.0                 # blimp 2: every rotor at full thrust
    bat.step(af, 1e-6)                      # sets the current, barely touches the charge
    v = bat.voltage_v()
    # Full charge: 4.2 V minus the internal resistance times the current.
    assert v[0] == pytest.approx(p.ocv_table[-1][1] - p.idle_current_a * p.internal_resistance_ohm,
                                 abs=1e-3)
    loaded = p.idle_current_a + 4 * p.rotor_current_a
    assert v[1] == pytest.approx(p.ocv_table[-1][1] - loaded * p.internal_resistance_ohm, abs=2e-3)
    for _ in range(60):                     # an hour at full load empties the 0.35 Ah cell
        bat.step(af, 60.0)
    assert bat.soc[1] == 0.0 and bat.voltage_v()[1] < 3.3


def test_telemetry_radio_bandwidth_and_latency():
    p = RADIO_PRESETS["telemetry57600"]
    ch = Channel(RadioParams(**{**p.__dict__, "loss": 0.0, "jitter_s": 0.0,
                                "buffer_bytes": 1 << 20}), np.random.default_rng(0))
    ch.send(0, bytes(5760))                 # one second of air time at 57600 baud 8N1
    latency_us = int(p.latency_s * 1e6)
    # Nothing before the first frame's air time plus latency; not all before 1 s + latency.
    first_frame_us = int(p.frame_bytes / p.bytes_per_s * 1e6)
    assert ch.receive(first_frame_us + latency_us - 1) == b""
    early = len(ch.receive(900_000 + latency_us))
    assert 0 < early < 5760
    rest = len(ch.receive(1_000_000 + latency_us + 1))
    assert early + rest == 5760


def test_radio_loss_rate_and_order():
    p = RadioParams("lossy", bytes_per_s=math.inf, latency_s=0.01, jitter_s=0.02, loss=0.05)
    ch = Channel(p, np.random.default_rng(5))
    frames = 20000
    for i in range(frames):
        ch.send(i * 100, i.to_bytes(4, "big"))
    data = ch.receive(10**12)
    seq = [int.from_bytes(data[i:i + 4], "big") for i in range(0, len(data), 4)]
    assert seq == sorted(seq)                          # jitter never reorders a serial link
    lost = frames - len(seq)
    # Binomial: 5 % of 20000 = 1000 +- 31 (1 sigma); allow 4 sigma.
    assert abs(lost - 1000) < 4 * math.sqrt(frames * 0.05 * 0.95)
    assert ch.lost_frames == lost


def test_radio_buffer_overflow_drops_bytes():
    p = RADIO_PRESETS["telemetry57600"]
    ch = Channel(RadioParams(**{**p.__dict__, "loss": 0.0}), np.random.default_rng(0))
    ch.send(0, bytes(10_000))               # far more than the 2 KB buffer at once
    assert ch.dropped_bytes > 0
    assert ch.sent_bytes <= p.buffer_bytes + p.frame_bytes
