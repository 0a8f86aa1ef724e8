/* Attitude filter: Mahony explicit complementary filter (gyro + accelerometer, no magnetometer) on
 * a body-to-NED quaternion, with gyro-bias integral and a rest calibration helper. See
 * att_filter.h for frames and conventions. */
#include "att_filter.h"

#include <math.h>
#include <string.h>

#define TIME_CAP_S 1.0e6f

static bool finite3(const float v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static void quat_from_euler(float q[4], float roll, float pitch, float yaw)
{
    const float cr = cosf(0.5f * roll), sr = sinf(0.5f * roll);
    const float cp = cosf(0.5f * pitch), sp = sinf(0.5f * pitch);
    const float cy = cosf(0.5f * yaw), sy = sinf(0.5f * yaw);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

/* Third row of the body-to-NED rotation matrix: NED z of each body axis. */
static void quat_row_z(const float q[4], float r[3])
{
    r[0] = 2.0f * (q[1] * q[3] - q[0] * q[2]);
    r[1] = 2.0f * (q[2] * q[3] + q[0] * q[1]);
    r[2] = q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3];
}

static void refresh_euler(att_filter_state_t *s)
{
    const float *q = s->q;
    s->roll_rad = atan2f(2.0f * (q[0] * q[1] + q[2] * q[3]), 1.0f - 2.0f * (q[1] * q[1] + q[2] * q[2]));
    s->pitch_rad = asinf(clampf(2.0f * (q[0] * q[2] - q[3] * q[1]), -1.0f, 1.0f));
    s->yaw_rad = atan2f(2.0f * (q[0] * q[3] + q[1] * q[2]), 1.0f - 2.0f * (q[2] * q[2] + q[3] * q[3]));
}

static bool accel_usable(const att_filter_params_t *p, const float f[3], float *norm)
{
    *norm = sqrtf(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    return fabsf(*norm - ATT_GRAVITY_M_S2) < p->acc_tol_m_s2 && *norm > 0.1f;
}

void att_filter_reset(att_filter_state_t *s)
{
    memset(s, 0, sizeof(*s));
    s->q[0] = 1.0f;
    s->since_acc_s = TIME_CAP_S;
}

void att_filter_init(att_filter_state_t *s, float roll_rad, float pitch_rad, float yaw_rad)
{
    quat_from_euler(s->q, roll_rad, pitch_rad, yaw_rad);
    refresh_euler(s);
    s->initialised = true;
    s->settle_s = ATT_SETTLE_S;
}

void att_filter_set_bias(att_filter_state_t *s, const att_filter_params_t *p,
                         const float bias_rad_s[3])
{
    for (int i = 0; i < 3; i++) {
        const float b = isfinite(bias_rad_s[i]) ? bias_rad_s[i] : 0.0f;
        s->bias_rad_s[i] = clampf(b, -p->bias_max_rad_s, p->bias_max_rad_s);
    }
}

bool att_filter_update(att_filter_state_t *s, const att_filter_params_t *p,
                       const att_filter_input_t *in, float dt_s)
{
    if (!finite3(in->gyro_rad_s) || !finite3(in->accel_m_s2) || !isfinite(dt_s) || dt_s <= 0.0f ||
        dt_s > 1.0f) {
        if (s->rejected_inputs < UINT32_MAX) {
            s->rejected_inputs++;
        }
        return false;
    }
    const float *f = in->accel_m_s2;
    float fn;
    const bool acc_ok = accel_usable(p, f, &fn);
    float w[3];
    for (int i = 0; i < 3; i++) {
        s->rate_rad_s[i] = in->gyro_rad_s[i] - s->bias_rad_s[i];
        w[i] = s->rate_rad_s[i];
    }
    s->acc_used = false;
    if (!s->initialised) {
        if (acc_ok) {
            /* f = R^T (0, 0, -g): fx = g sin(pitch), fy = -g sin(roll) cos(pitch), ... */
            const float roll = atan2f(-f[1], -f[2]);
            const float pitch = atan2f(f[0], sqrtf(f[1] * f[1] + f[2] * f[2]));
            att_filter_init(s, roll, pitch, 0.0f);
            s->acc_used = true;
            s->since_acc_s = 0.0f;
        } else {
            s->since_acc_s = fminf(s->since_acc_s + dt_s, TIME_CAP_S);
        }
        return true;
    }
    if (acc_ok) {
        /* Measured and predicted specific-force directions; e = a x v turns v towards a. */
        const float a[3] = {f[0] / fn, f[1] / fn, f[2] / fn};
        float rz[3];
        quat_row_z(s->q, rz);
        const float v[3] = {-rz[0], -rz[1], -rz[2]};
        const float e[3] = {a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2],
                            a[0] * v[1] - a[1] * v[0]};
        const bool settling = s->settle_s > 0.0f;
        const float kp = settling ? ATT_SETTLE_GAIN * p->kp : p->kp;
        const bool learn = !settling && p->ki > 0.0f &&
                           e[0] * e[0] + e[1] * e[1] + e[2] * e[2] <
                               ATT_BIAS_LEARN_ERR * ATT_BIAS_LEARN_ERR;
        for (int i = 0; i < 3; i++) {
            if (learn) {
                s->bias_rad_s[i] = clampf(s->bias_rad_s[i] - p->ki * e[i] * dt_s,
                                          -p->bias_max_rad_s, p->bias_max_rad_s);
            }
            w[i] += kp * e[i];
        }
        s->acc_used = true;
        s->since_acc_s = 0.0f;
    } else {
        s->since_acc_s = fminf(s->since_acc_s + dt_s, TIME_CAP_S);
    }
    s->settle_s = fmaxf(s->settle_s - dt_s, 0.0f);
    /* q += 0.5 q (x) (0, w) dt, then renormalise. */
    float *q = s->q;
    const float h = 0.5f * dt_s;
    const float dq[4] = {
        -q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
        q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
        q[0] * w[1] - q[1] * w[2] + q[3] * w[0],
        q[0] * w[2] + q[1] * w[1] - q[2] * w[0],
    };
    float n2 = 0.0f;
    for (int i = 0; i < 4; i++) {
        q[i] += h * dq[i];
        n2 += q[i] * q[i];
    }
    const float inv = 1.0f / sqrtf(n2);
    for (int i = 0; i < 4; i++) {
        q[i] *= inv;
    }
    refresh_euler(s);
    return true;
}

uint8_t att_filter_health(const att_filter_state_t *s, const att_filter_params_t *p)
{
    return (s->initialised && s->since_acc_s < p->acc_timeout_s) ? ATT_FILTER_HEALTH_OK : 0u;
}

float att_filter_accel_up_m_s2(const att_filter_state_t *s, const float accel_m_s2[3])
{
    float rz[3];
    quat_row_z(s->q, rz);
    const float fz_ned = rz[0] * accel_m_s2[0] + rz[1] * accel_m_s2[1] + rz[2] * accel_m_s2[2];
    return -fz_ned - ATT_GRAVITY_M_S2;
}

void att_gyro_cal_reset(att_gyro_cal_t *c)
{
    memset(c, 0, sizeof(*c));
}

att_gyro_cal_result_t att_gyro_cal_add(att_gyro_cal_t *c, const att_gyro_cal_params_t *p,
                                       const att_filter_input_t *in, float bias_out[3])
{
    if (c->moved || !finite3(in->gyro_rad_s) || !finite3(in->accel_m_s2)) {
        c->moved = true;
        return ATT_GYRO_CAL_MOVED;
    }
    if (c->count == 0u) {
        memcpy(c->first_gyro_rad_s, in->gyro_rad_s, sizeof(c->first_gyro_rad_s));
        memcpy(c->first_acc_m_s2, in->accel_m_s2, sizeof(c->first_acc_m_s2));
    }
    for (int i = 0; i < 3; i++) {
        if (fabsf(in->gyro_rad_s[i] - c->first_gyro_rad_s[i]) > p->gyro_tol_rad_s ||
            fabsf(in->accel_m_s2[i] - c->first_acc_m_s2[i]) > p->acc_tol_m_s2) {
            c->moved = true;
            return ATT_GYRO_CAL_MOVED;
        }
    }
    if (c->count < UINT32_MAX) {
        for (int i = 0; i < 3; i++) {
            c->sum_rad_s[i] += in->gyro_rad_s[i];
        }
        c->count++;
    }
    const uint32_t needed = p->samples_needed > 0u ? p->samples_needed : 1u;
    if (c->count < needed) {
        return ATT_GYRO_CAL_RUNNING;
    }
    if (bias_out != NULL) {
        for (int i = 0; i < 3; i++) {
            bias_out[i] = c->sum_rad_s[i] / (float)c->count;
        }
    }
    return ATT_GYRO_CAL_DONE;
}

size_t att_filter_sizeof_state(void) { return sizeof(att_filter_state_t); }
size_t att_filter_sizeof_params(void) { return sizeof(att_filter_params_t); }
size_t att_filter_sizeof_input(void) { return sizeof(att_filter_input_t); }
size_t att_gyro_cal_sizeof(void) { return sizeof(att_gyro_cal_t); }
