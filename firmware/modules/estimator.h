/* Estimator module: reads the IMU and the altimeter through the HAL and runs the attitude filter
 * (lib/att_filter) and the altitude Kalman filter (lib/alt_kf) on them; also runs the gyro-bias
 * calibration on request. The filters are pure; this module only does the I/O around them. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "hal/sensor.h"
#include "lib/alt_kf.h"
#include "lib/att_filter.h"

typedef struct {
    att_filter_params_t att;
    alt_kf_params_t alt;
    att_gyro_cal_params_t gyro_cal;
} estimator_params_t;

typedef enum {
    ESTIMATOR_CAL_IDLE = 0,
    ESTIMATOR_CAL_RUNNING,
    ESTIMATOR_CAL_DONE,    /* result installed (reported once, then IDLE) */
    ESTIMATOR_CAL_FAILED,  /* the blimp moved (reported once, then IDLE) */
} estimator_cal_t;

typedef struct {
    att_filter_state_t att;
    alt_kf_state_t alt;
    att_gyro_cal_t cal;
    estimator_cal_t cal_state;
    float range_m;          /* [m] latest raw range (any validity) */
    float accel_up_m_s2;    /* [m/s^2] last vertical acceleration fed to alt_kf */
    uint32_t imu_missing;   /* steps without a new IMU sample (saturates) */
    float imu_age_s;        /* [s] since the last IMU sample (stops growing at 1e6) */
    bool have_imu;          /* an IMU sample was ever read */
    hal_sensor_fault_t imu_fault, alt_fault;   /* what the board's drivers report (hal/sensor.h) */
} estimator_t;

void estimator_reset(estimator_t *e);
/* One step: read HAL sensors, update both filters over dt_s. */
void estimator_update(estimator_t *e, const estimator_params_t *p, float dt_s);
/* BLIMP_ESTIMATOR_* health bits of both filters; ATTITUDE_OK also needs an IMU without a fault
 * that delivered a sample within ATT_ACC_TIMEOUT, HEIGHT_OK an altimeter without a fault. */
uint8_t estimator_health(const estimator_t *e, const estimator_params_t *p);
/* Start a gyro calibration; false when one is already running. */
bool estimator_start_gyro_cal(estimator_t *e);
/* The IMU delivers: no fault, and a sample within ATT_ACC_TIMEOUT (the attitude is then at worst
 * gyro-only, still fit to fly on; without it the attitude and rates are frozen). */
bool estimator_imu_ok(const estimator_t *e, const estimator_params_t *p);
/* Words for a sensor fault, for STATUSTEXT ("no answer", "wrong chip id", ...). */
const char *estimator_fault_name(hal_sensor_fault_t f);
