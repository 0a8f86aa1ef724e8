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
    } else if (e->imu_missing < UINT32_MAX) {
        e->imu_missing++;
    }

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
    return (uint8_t)(att_filter_health(&e->att, &p->att) | alt_kf_health(&e->alt, &p->alt));
}
