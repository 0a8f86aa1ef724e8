/* HAL: the inertial sensor. One sample = gyro rates and specific force in the body FRD frame.
 * At rest and level the accelerometer reads (0, 0, -9.81) m/s^2 (specific force, FRD z down). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "hal/sensor.h"

typedef struct {
    float gyro_rad_s[3];   /* [rad/s] body FRD angular rate */
    float accel_m_s2[3];   /* [m/s^2] body FRD specific force */
    uint64_t time_us;      /* [us] board time when sampled */
} hal_imu_sample_t;

/* Latest sample. Returns false when the sensor has no new sample or has failed. */
bool hal_imu_read(hal_imu_sample_t *out);
/* HAL_SENSOR_OK while the IMU delivers trustworthy samples; otherwise why not. */
hal_sensor_fault_t hal_imu_fault(void);
