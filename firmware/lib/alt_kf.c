/* Altitude Kalman filter [height, climb rate, accel bias]: one predict driven by the vertical
 * acceleration, one scalar update with an innovation gate, and one measurement model, the
 * tilt-corrected laser range h = r cos(roll) cos(pitch). Plus the bookkeeping around the
 * altimeter: out-of-range readings, gate rejections, re-initialisation after a long run of
 * rejections, and the stuck-sensor detector. See alt_kf.h. */
#include "alt_kf.h"

#include <math.h>
#include <string.h>

#define TIME_CAP_S 1.0e6f
#define P_MIN 1.0e-9f
#define INIT_VEL_VAR 0.01f   /* [(m/s)^2] climb rate at the first reading: at rest, give or take */
#define INIT_BIAS_VAR 0.04f  /* [(m/s^2)^2] accelerometer bias before any reading */

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static void add_time(float *t, float dt_s)
{
    *t = fminf(*t + dt_s, TIME_CAP_S);
}

static void count(uint32_t *c)
{
    if (*c < UINT32_MAX) {
        (*c)++;
    }
}

void alt_kf_reset(alt_kf_state_t *s)
{
    memset(s, 0, sizeof(*s));
    s->since_accept_s = TIME_CAP_S;
}

bool alt_kf_predict(alt_kf_state_t *s, const alt_kf_params_t *p, float accel_up_m_s2, float dt_s)
{
    if (!isfinite(accel_up_m_s2) || !isfinite(dt_s) || dt_s <= 0.0f || dt_s > 1.0f) {
        count(&s->rejected_inputs);
        return false;
    }
    add_time(&s->since_accept_s, dt_s);
    if (s->last_rejected) {
        add_time(&s->rejected_run_s, dt_s);
    }
    if (s->has_last_range) {
        /* Stuck detector: how far the accelerometer alone says we went since the range froze. */
        add_time(&s->same_range_s, dt_s);
        s->stuck_vel_m_s += (accel_up_m_s2 - s->stuck_bias_m_s2) * dt_s;
        s->stuck_disp_m = clampf(s->stuck_disp_m + s->stuck_vel_m_s * dt_s, -TIME_CAP_S, TIME_CAP_S);
    }
    if (!s->initialised) {
        return true;
    }
    /* x' = F x + G a, F = [1 dt -dt^2/2; 0 1 -dt; 0 0 1]. */
    float *x = s->x;
    const float a = accel_up_m_s2 - x[2];
    const float dt2 = 0.5f * dt_s * dt_s;
    x[0] += x[1] * dt_s + a * dt2;
    x[1] += a * dt_s;
    /* P' = F P F^T + Q (white accel noise through [dt^3/3 dt^2/2; dt^2/2 dt], bias random walk). */
    const float F[3][3] = {{1.0f, dt_s, -dt2}, {0.0f, 1.0f, -dt_s}, {0.0f, 0.0f, 1.0f}};
    float FP[3][3];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            FP[i][j] = F[i][0] * s->P[0][j] + F[i][1] * s->P[1][j] + F[i][2] * s->P[2][j];
        }
    }
    for (int i = 0; i < 3; i++) {
        for (int j = i; j < 3; j++) {
            const float v = FP[i][0] * F[j][0] + FP[i][1] * F[j][1] + FP[i][2] * F[j][2];
            s->P[i][j] = v;
            s->P[j][i] = v;
        }
    }
    const float qa = p->acc_noise * p->acc_noise;
    const float qb = p->bias_noise * p->bias_noise;
    s->P[0][0] += qa * dt_s * dt_s * dt_s / 3.0f;
    s->P[0][1] += qa * dt2;
    s->P[1][0] += qa * dt2;
    s->P[1][1] += qa * dt_s;
    s->P[2][2] += qb * dt_s;
    for (int i = 0; i < 3; i++) {
        s->P[i][i] = clampf(s->P[i][i], P_MIN, TIME_CAP_S);
    }
    return true;
}

/* Measurement model of the laser altimeter: height = range cos(roll) cos(pitch), H = [1 0 0].
 * Returns false when the reading is unusable (flagged, non-finite, out of range, too tilted). */
static bool mm_tilted_range(const alt_kf_params_t *p, const alt_kf_range_t *in, float *z,
                            float *r_var)
{
    if (!in->valid || !isfinite(in->range_m) || !isfinite(in->roll_rad) ||
        !isfinite(in->pitch_rad) || in->range_m < p->range_min_m || in->range_m > p->range_max_m) {
        return false;
    }
    const float tilt_cos = cosf(in->roll_rad) * cosf(in->pitch_rad);
    if (tilt_cos < cosf(p->tilt_max_rad)) {
        return false;
    }
    *z = in->range_m * tilt_cos;
    *r_var = p->range_noise_m * p->range_noise_m;
    return true;
}

/* Kalman core: scalar update of the height with H = [1 0 0], gated at gate_sigma. */
static bool fuse_height(alt_kf_state_t *s, const alt_kf_params_t *p, float z, float r_var)
{
    const float y = z - s->x[0];
    const float S = s->P[0][0] + r_var;
    s->innovation_m = y;
    if (y * y > p->gate_sigma * p->gate_sigma * S) {
        return false;
    }
    float K[3];
    for (int i = 0; i < 3; i++) {
        K[i] = s->P[i][0] / S;
        s->x[i] += K[i] * y;
    }
    const float P0[3] = {s->P[0][0], s->P[0][1], s->P[0][2]};
    for (int i = 0; i < 3; i++) {
        for (int j = i; j < 3; j++) {
            const float v = s->P[i][j] - K[i] * P0[j];
            s->P[i][j] = v;
            s->P[j][i] = v;
        }
        s->P[i][i] = fmaxf(s->P[i][i], P_MIN);
    }
    s->x[2] = clampf(s->x[2], -p->bias_max_m_s2, p->bias_max_m_s2);
    return true;
}

/* Set the height from a reading; climb rate and bias are kept (reset to 0 on the first one). */
static void init_height(alt_kf_state_t *s, float z, float r_var)
{
    if (!s->initialised) {
        memset(s->x, 0, sizeof(s->x));
        memset(s->P, 0, sizeof(s->P));
        s->P[1][1] = INIT_VEL_VAR;
        s->P[2][2] = INIT_BIAS_VAR;
    }
    s->x[0] = z;
    s->P[0][0] = r_var;
    s->P[0][1] = s->P[1][0] = 0.0f;
    s->P[0][2] = s->P[2][0] = 0.0f;
    s->initialised = true;
}

/* Stuck detector: a new run starts whenever the range moves by more than stuck_eps_m. */
static void track_stuck(alt_kf_state_t *s, const alt_kf_params_t *p, float range_m)
{
    if (!s->has_last_range || fabsf(range_m - s->last_range_m) > p->stuck_eps_m) {
        s->has_last_range = true;
        s->last_range_m = range_m;
        s->same_range_s = 0.0f;
        s->stuck_vel_m_s = s->initialised ? s->x[1] : 0.0f;
        s->stuck_disp_m = 0.0f;
        s->stuck_bias_m_s2 = s->x[2];
        s->stuck_h0_m = s->x[0];
        s->stuck = false;
        return;
    }
    if (!s->stuck && s->same_range_s >= p->stuck_time_s &&
        fabsf(s->stuck_disp_m) >= p->stuck_move_m) {
        s->stuck = true;
        if (s->initialised) {
            /* The frozen readings fused so far dragged the estimate; go back to the accelerometer
             * track since the freeze, with the uncertainty of the distance it covered. */
            s->x[0] = s->stuck_h0_m + s->stuck_disp_m;
            s->x[1] = s->stuck_vel_m_s;
            s->x[2] = s->stuck_bias_m_s2;
            s->P[0][0] += s->stuck_disp_m * s->stuck_disp_m;
            s->P[1][1] += p->stuck_move_m * p->stuck_move_m;
        }
    }
}

alt_kf_result_t alt_kf_update_range(alt_kf_state_t *s, const alt_kf_params_t *p,
                                    const alt_kf_range_t *in)
{
    float z, r_var;
    if (!mm_tilted_range(p, in, &z, &r_var)) {
        s->last_out_of_range = true;
        count(&s->out_of_range);
        return ALT_KF_OUT_OF_RANGE;
    }
    s->last_out_of_range = false;
    s->meas_height_m = z;
    track_stuck(s, p, in->range_m);
    if (s->stuck) {
        count(&s->stuck_count);
        return ALT_KF_STUCK;
    }
    alt_kf_result_t result = ALT_KF_ACCEPTED;
    if (!s->initialised) {
        init_height(s, z, r_var);
        s->innovation_m = 0.0f;
        result = ALT_KF_INITIALISED;
    } else if (!fuse_height(s, p, z, r_var)) {
        count(&s->rejected);
        if (!s->last_rejected) {
            s->last_rejected = true;
            s->rejected_run_s = 0.0f;
        }
        if (s->rejected_run_s < p->reject_reset_s) {
            return ALT_KF_REJECTED;
        }
        /* Rejected for too long: the floor moved (or we were wrong); believe the sensor. */
        init_height(s, z, r_var);
        count(&s->resets);
        result = ALT_KF_INITIALISED;
    }
    s->last_rejected = false;
    s->rejected_run_s = 0.0f;
    s->since_accept_s = 0.0f;
    count(&s->accepted);
    return result;
}

alt_kf_result_t alt_kf_update(alt_kf_state_t *s, const alt_kf_params_t *p,
                              const alt_kf_input_t *in, float dt_s)
{
    alt_kf_predict(s, p, in->accel_up_m_s2, dt_s);
    return in->has_range ? alt_kf_update_range(s, p, &in->range) : ALT_KF_ACCEPTED;
}

uint8_t alt_kf_health(const alt_kf_state_t *s, const alt_kf_params_t *p)
{
    uint8_t h = 0u;
    if (s->initialised && !s->stuck && s->since_accept_s < p->timeout_s) {
        h |= ALT_KF_HEALTH_HEIGHT_OK;
    }
    if (s->last_out_of_range) {
        h |= ALT_KF_HEALTH_OUT_OF_RANGE;
    }
    if (s->last_rejected) {
        h |= ALT_KF_HEALTH_REJECTED;
    }
    if (s->stuck) {
        h |= ALT_KF_HEALTH_STUCK;
    }
    return h;
}

size_t alt_kf_sizeof_state(void) { return sizeof(alt_kf_state_t); }
size_t alt_kf_sizeof_params(void) { return sizeof(alt_kf_params_t); }
size_t alt_kf_sizeof_input(void) { return sizeof(alt_kf_input_t); }
