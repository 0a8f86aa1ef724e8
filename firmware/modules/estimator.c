/* Estimator module (see estimator.h): HAL sensors -> attitude filter + altitude Kalman filter. */
#include "estimator.h"

#include <string.h>

#include "hal/altimeter.h"
#include "hal/imu.h"

void estimator_reset(estimator_t *e)
{
    memset(e, 0, sizeof *e);
    att_filter_reset(&e->att);
    alt_kf_reset(&e->alt);
    att_gyro_cal_reset(&e->cal);
    e->range_m = -1.0f;
}

bool estimator_start_gyro_cal(estimator_t *e)
{
    if (e->cal_state == ESTIMATOR_CAL_RUNNING) return false;
    att_gyro_cal_reset(&e->cal);
    e->cal_state = ESTIMATOR_CAL_RUNNING;
    return true;
}

void estimator_update(estimator_t *e, const estimator_params_t *p, float dt_s)
{
    hal_imu_sample_t imu;
    bool new_imu = hal_imu_read(&imu);
    att_filter_input_t in;
    if (new_imu) {
        memcpy(in.gyro_rad_s, imu.gyro_rad_s, sizeof in.gyro_rad_s);
        memcpy(in.accel_m_s2, imu.accel_m_s2, sizeof in.accel_m_s2);
        e->have_imu = true;
        att_filter_update(&e->att, &p->att, &in, dt_s);
        if (e->cal_state == ESTIMATOR_CAL_RUNNING) {
            float bias[3];
            att_gyro_cal_result_t r = att_gyro_cal_add(&e->cal, &p->gyro_cal, &in, bias);
            if (r == ATT_GYRO_CAL_DONE) {
                att_filter_set_bias(&e->att, &p->att, bias);
                e->cal_state = ESTIMATOR_CAL_DONE;
            } else if (r == ATT_GYRO_CAL_MOVED) {
                e->cal_state = ESTIMATOR_CAL_FAILED;
            }
        }
        e->accel_up_m_s2 = att_filter_accel_up_m_s2(&e->att, imu.accel_m_s2);
        e->imu_age_s = 0.0f;
    } else {
        if (e->imu_missing < UINT32_MAX) e->imu_missing++;
        if (e->imu_age_s < 1e6f) e->imu_age_s += dt_s;
    }
    e->imu_fault = hal_imu_fault();
    e->alt_fault = hal_altimeter_fault();

    alt_kf_input_t alt_in;
    memset(&alt_in, 0, sizeof alt_in);
    alt_in.accel_up_m_s2 = new_imu ? e->accel_up_m_s2 : 0.0f;
    hal_altimeter_sample_t range;
    if (hal_altimeter_read(&range)) {
        e->range_m = range.range_m;
        alt_in.has_range = true;
        alt_in.range.range_m = range.range_m;
        alt_in.range.valid = range.valid;
        alt_in.range.roll_rad = e->att.roll_rad;
        alt_in.range.pitch_rad = e->att.pitch_rad;
    }
    alt_kf_update(&e->alt, &p->alt, &alt_in, dt_s);
}

uint8_t estimator_health(const estimator_t *e, const estimator_params_t *p)
{
    uint8_t h = (uint8_t)(att_filter_health(&e->att, &p->att) | alt_kf_health(&e->alt, &p->alt));
    /* the attitude filter cannot see a silent IMU (it only ages while it gets samples) */
    if (!estimator_imu_ok(e, p)) h &= (uint8_t)~ATT_FILTER_HEALTH_OK;
    if (e->alt_fault != HAL_SENSOR_OK) h &= (uint8_t)~ALT_KF_HEALTH_HEIGHT_OK;
    return h;
}

bool estimator_imu_ok(const estimator_t *e, const estimator_params_t *p)
{
    return e->have_imu && e->imu_fault == HAL_SENSOR_OK && e->imu_age_s < p->att.acc_timeout_s;
}

const char *estimator_fault_name(hal_sensor_fault_t f)
{
    switch (f) {
    case HAL_SENSOR_OK: return "ok";
    case HAL_SENSOR_NO_ANSWER: return "no answer";
    case HAL_SENSOR_WRONG_ID: return "wrong chip id";
    case HAL_SENSOR_BUS_TIMEOUT: return "bus timeout";
    case HAL_SENSOR_NO_DATA: return "no data-ready";
    case HAL_SENSOR_STUCK: return "stuck data";
    case HAL_SENSOR_OUT_OF_RANGE: return "out of range";
    default: return "unknown";
    }
}
