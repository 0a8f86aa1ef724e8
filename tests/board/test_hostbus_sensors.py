"""The STM32F405 board's own IMU and altimeter drivers (boards/stm32f405/imu*.c, altimeter.c),
compiled for the host over datasheet models of the ICM-42688-P, BMI088 (SPI) and VL53L1X (I2C)
(boards/hostbus): each chip is brought up and configured as the datasheet says, a known
acceleration, rate and range come out in SI units in the body FRD frame, and every bus fault ends
in a named STATUSTEXT, unhealthy SYS_STATUS bits and the ESTIMATOR failsafe, never in a hang."""

from __future__ import annotations

import pytest

from tests.board.hostbus import (
    ATTITUDE_OK,
    BMI088,
    BUS_TIMEOUT,
    DEV_ALT,
    DEV_IMU,
    DEV_IMU_GYRO,
    F_FREEZE,
    F_NO_BOOT,
    F_NO_DRDY,
    F_SILENT,
    F_TIMEOUT,
    F_WRONG_ID,
    FAULT_WORDS,
    FS_ESTIMATOR,
    HEIGHT_OK,
    ICM42688,
    NO_ANSWER,
    NO_DATA,
    OK,
    OUT_OF_RANGE,
    SENSOR_ACCEL,
    SENSOR_GYRO,
    SENSOR_LASER,
    STUCK,
    VL53L1X,
    WRONG_ID,
    Blimp,
    G,
    close,
    vec,
)


def test_each_chip_is_configured_as_its_datasheet_says():
    cases = [
        # ICM-42688-P: gyro and accel in low-noise mode (PWR_MGMT0 0x0F), +-500 dps / 1 kHz
        # (GYRO_CONFIG0 0x46), +-4 g / 1 kHz (ACCEL_CONFIG0 0x46)
        (ICM42688, "hostbus_icm_reg", {0x4E: 0x0F, 0x4F: 0x46, 0x50: 0x46}),
        # BMI088 accelerometer: active (ACC_PWR_CONF 0), on (ACC_PWR_CTRL 4), 1600 Hz normal filter
        # (ACC_CONF 0xAC), +-6 g (ACC_RANGE 1)
        (BMI088, "hostbus_bmi_acc_reg", {0x7C: 0x00, 0x7D: 0x04, 0x40: 0xAC, 0x41: 0x01}),
        # BMI088 gyroscope: +-500 dps (GYRO_RANGE 2), 1 kHz / 116 Hz (GYRO_BANDWIDTH 2)
        (BMI088, "hostbus_bmi_gyro_reg", {0x0F: 0x02, 0x10: 0x02}),
        # VL53L1X: long distance mode (0x4B 0x0A), VHV loop bound set after the first measurement
        # (0x0008 0x09), ranging (SYSTEM__MODE_START 0x40)
        (VL53L1X, "hostbus_vl53_reg", {0x004B: 0x0A, 0x0008: 0x09, 0x0087: 0x40}),
    ]
    for chip, reader, regs in cases:
        b = Blimp(chip | (VL53L1X if chip != VL53L1X else ICM42688))
        assert b.lib.hal_imu_fault() == OK and b.lib.hal_altimeter_fault() == OK, chip
        got = {r: getattr(b.lib, reader)(r) for r in regs}
        assert got == regs, (chip, reader)


@pytest.mark.parametrize("chip", [ICM42688, BMI088])
def test_imu_reports_a_known_acceleration_and_rate_in_si_units_body_frd(chip):
    cases = [
        # level at rest: +1 g on the chip's z (up) is (0, 0, -g) specific force in FRD
        ((0.0, 0.0, G), (0.0, 0.0, 0.0), (0.0, 0.0, -G), (0.0, 0.0, 0.0)),
        # chip y (left) and z (up) flip sign into FRD (right, down); rates the same way
        ((1.0, -2.0, 9.0), (0.5, -0.25, 1.0), (1.0, 2.0, -9.0), (0.5, 0.25, -1.0)),
        # near full scale: 3.9 g (range +-4 g on the ICM, +-6 g on the BMI088), 8 rad/s (+-500 dps)
        ((3.9 * G, 0.0, 0.0), (0.0, 0.0, 8.0), (3.9 * G, 0.0, 0.0), (0.0, 0.0, -8.0)),
    ]
    b = Blimp(chip | VL53L1X, noise=0)
    for accel_chip, gyro_chip, accel_frd, gyro_frd in cases:
        b.lib.hostbus_imu_set(vec(accel_chip), vec(gyro_chip))
        b.advance(0.01)
        s = b.imu()
        assert s is not None, (chip, accel_chip)
        # one count of quantisation (<= 1.8e-3 m/s^2, 2.7e-4 rad/s) + the datasheet's 65.5 vs 65.536
        tol_a = 2e-3 + 1e-3 * max(map(abs, accel_frd))
        tol_g = 3e-4 + 1e-3 * max(map(abs, gyro_frd))
        assert close(s.accel_m_s2, accel_frd, tol_a), (chip, list(s.accel_m_s2))
        assert close(s.gyro_rad_s, gyro_frd, tol_g), (chip, list(s.gyro_rad_s))


def test_altimeter_reports_the_range_in_metres_and_flags_beyond_its_reach():
    cases = [
        # (target distance [m], reading [m] or None when the sensor flags it)
        (0.10, 0.10),     # near
        (1.234, 1.234),   # mid, to the millimetre
        (3.95, 3.95),     # near the long mode's 4 m
        (6.0, None),      # beyond 4 m: range status "signal fail", reported invalid
    ]
    b = Blimp(ICM42688 | VL53L1X, noise=0)
    for distance, want in cases:
        b.lib.hostbus_range_set(distance)
        b.advance(0.1)    # one measurement period of the model
        s = b.altimeter()
        assert s is not None, distance
        if want is None:
            assert not s.valid, distance
        else:
            assert s.valid and abs(s.range_m - want) < 1.5e-3, (distance, s.range_m)


IMU_HEALTH = SENSOR_GYRO | SENSOR_ACCEL
# (case, chips, device, fault, arg, at boot?, what the drivers report, sensor name in STATUSTEXT)
FAULTS = [
    # ICM-42688-P fitted, another chip answers WHO_AM_I
    ("icm wrong WHO_AM_I", ICM42688, DEV_IMU, F_WRONG_ID, 0x12, True, WRONG_ID, "IMU"),
    # nobody on the IMU select, MISO pulled high / low
    ("icm absent, MISO high", ICM42688, DEV_IMU, F_SILENT, 0xFF, True, NO_ANSWER, "IMU"),
    ("icm absent, MISO low", ICM42688, DEV_IMU, F_SILENT, 0x00, True, NO_ANSWER, "IMU"),
    # the SPI transfer never completes at bring-up
    ("icm bus timeout at boot", ICM42688, DEV_IMU, F_TIMEOUT, 0, True, BUS_TIMEOUT, "IMU"),
    # in flight: the chip comes off the bus (MISO high), the bus hangs, the data freezes,
    # data-ready stops, the acceleration leaves the +-4 g range
    ("icm cut off in flight", ICM42688, DEV_IMU, F_SILENT, 0xFF, False, NO_ANSWER, "IMU"),
    ("icm silent (MISO low) in flight", ICM42688, DEV_IMU, F_SILENT, 0x00, False, NO_DATA, "IMU"),
    ("icm bus timeout in flight", ICM42688, DEV_IMU, F_TIMEOUT, 0, False, BUS_TIMEOUT, "IMU"),
    ("icm stuck data", ICM42688, DEV_IMU, F_FREEZE, 0, False, STUCK, "IMU"),
    ("icm no data-ready", ICM42688, DEV_IMU, F_NO_DRDY, 0, False, NO_DATA, "IMU"),
    ("icm out of range", ICM42688, DEV_IMU, "saturate", 0, False, OUT_OF_RANGE, "IMU"),
    # BMI088 fitted: wrong accelerometer id, gyroscope absent, in flight a frozen gyroscope beside
    # a live accelerometer, the accelerometer's data-ready stopping
    ("bmi088 wrong ACC_CHIP_ID", BMI088, DEV_IMU, F_WRONG_ID, 0x1A, True, WRONG_ID, "IMU"),
    ("bmi088 gyro absent", BMI088, DEV_IMU_GYRO, F_SILENT, 0x00, True, NO_ANSWER, "IMU"),
    ("bmi088 gyro stuck", BMI088, DEV_IMU_GYRO, F_FREEZE, 0, False, STUCK, "IMU"),
    ("bmi088 accel no data-ready", BMI088, DEV_IMU, F_NO_DRDY, 0, False, NO_DATA, "IMU"),
    ("bmi088 out of range", BMI088, DEV_IMU, "saturate", 0, False, OUT_OF_RANGE, "IMU"),
    # VL53L1X: address NACKed (absent), another model id, SCL held low, firmware never boots,
    # the first measurement never comes
    ("vl53 NACK at boot", VL53L1X, DEV_ALT, F_SILENT, 0, True, NO_ANSWER, "altimeter"),
    ("vl53 wrong model id", VL53L1X, DEV_ALT, F_WRONG_ID, 0xEEAA, True, WRONG_ID, "altimeter"),
    ("vl53 bus timeout at boot", VL53L1X, DEV_ALT, F_TIMEOUT, 0, True, BUS_TIMEOUT, "altimeter"),
    ("vl53 never boots", VL53L1X, DEV_ALT, F_NO_BOOT, 0, True, NO_DATA, "altimeter"),
    ("vl53 no first measurement", VL53L1X, DEV_ALT, F_NO_DRDY, 0, True, NO_DATA, "altimeter"),
    # in flight: NACKs, a hung bus, a frozen result, no data-ready, the floor beyond 4 m
    ("vl53 NACK in flight", VL53L1X, DEV_ALT, F_SILENT, 0, False, NO_ANSWER, "altimeter"),
    ("vl53 bus timeout in flight", VL53L1X, DEV_ALT, F_TIMEOUT, 0, False, BUS_TIMEOUT, "altimeter"),
    ("vl53 stuck data", VL53L1X, DEV_ALT, F_FREEZE, 0, False, STUCK, "altimeter"),
    ("vl53 no data-ready", VL53L1X, DEV_ALT, F_NO_DRDY, 0, False, NO_DATA, "altimeter"),
    ("vl53 out of range", VL53L1X, DEV_ALT, "far", 0, False, OUT_OF_RANGE, "altimeter"),
]


def _inject(b: Blimp, dev, fault, arg):
    if fault == "saturate":     # a knock beyond full scale, held (+-4 g, +-6 g; +-500 dps)
        b.lib.hostbus_imu_set(vec((0.0, 0.0, 8.0 * G)), vec((0.0, 0.0, 12.0)))
    elif fault == "far":        # the floor drops away beyond the long mode's 4 m
        b.lib.hostbus_range_set(6.0)
    else:
        b.lib.hostbus_fault(dev, fault, arg)


@pytest.mark.parametrize("case,chip,dev,fault,arg,at_boot,want,sensor", FAULTS,
                         ids=[f[0] for f in FAULTS])
def test_each_sensor_fault_ends_in_a_health_flag_and_the_failsafe(dialect, case, chip, dev, fault,
                                                                  arg, at_boot, want, sensor):
    other = VL53L1X if sensor == "IMU" else ICM42688
    b = Blimp(chip | other, boot_faults=[(dev, fault, arg)] if at_boot else [], dialect=dialect)
    assert b.boot_us < 1_000_000, "the bring-up's waits are bounded"   # [us] of model time
    b.step(2.0)
    b.arm()
    b.lib.hostbus_imu_set(vec((-0.1 * G, 0.0, G)), vec((0.0, 0.0, 0.0)))   # nose 0.1 rad up
    b.step(1.0, setpoint=True)
    if not at_boot:
        s = b.status
        assert s.failsafe == 0 and s.estimator_health & (ATTITUDE_OK | HEIGHT_OK) == 3, case
        assert abs(s.rotor[2] - s.rotor[3]) > 0.01, "the pitch loop works against the tilt"
        _inject(b, dev, fault, arg)
    b.step(4.0, setpoint=True)

    assert (b.lib.hal_imu_fault() if sensor == "IMU" else b.lib.hal_altimeter_fault()) == want, case
    texts = b.texts()
    assert f"{sensor} fault: {FAULT_WORDS[want]}" in texts, (case, texts)
    assert "failsafe on: estimator unhealthy" in texts, (case, texts)
    s = b.status
    assert s.time_us == b.t_us, "the main loop kept running"
    assert s.armed and s.failsafe & FS_ESTIMATOR, case
    sys_status = b.last("SYS_STATUS")
    assert sys_status is not None
    bad = IMU_HEALTH if sensor == "IMU" else SENSOR_LASER
    assert sys_status.onboard_control_sensors_health & bad == 0, case
    assert sys_status.onboard_control_sensors_present & bad == bad, case
    front, rear = s.rotor[2], s.rotor[3]
    if sensor == "IMU":
        # no pitch torque from a frozen attitude: the vertical rotors differ by nothing
        assert abs(front - rear) < 1e-6, (case, front, rear)
        assert s.estimator_health & ATTITUDE_OK == 0
    else:
        # vertical force 0 in the height loop; the pitch loop still levels (small torque)
        assert abs(front + rear) < 1e-3, (case, front, rear)
        assert s.estimator_health & HEIGHT_OK == 0
