/* Swing reducer: damping torque against the pendulum swing in pitch and roll, from the gyro rates
 * through a washout (first-order high-pass) and a continuous deadband, limited. See swing.h. */
#include "swing.h"

#include <math.h>
#include <string.h>

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* Continuous deadband: 0 inside, shifted by the band outside (no jump at the edge). */
static float deadband(float x, float band)
{
    const float m = fabsf(x) - band;
    if (m <= 0.0f) {
        return 0.0f;
    }
    return x > 0.0f ? m : -m;
}

/* y_k = a (y_{k-1} + x_k - x_{k-1}), a = tau / (tau + dt); tau = 0 passes x through. */
static float washout(float *y, float *x_prev, float x, float tau_s, float dt_s)
{
    if (tau_s > 0.0f) {
        *y = tau_s / (tau_s + dt_s) * (*y + x - *x_prev);
    } else {
        *y = x;
    }
    *x_prev = x;
    return *y;
}

static float damp(float hp, float kd, float band, float max_nm, bool *limited)
{
    const float t = -kd * deadband(hp, band);
    const float lim = fabsf(max_nm);
    const float out = clampf(t, -lim, lim);
    if (out != t) {
        *limited = true;
    }
    return out;
}

void swing_reset(swing_state_t *s)
{
    memset(s, 0, sizeof(*s));
}

float swing_update(swing_state_t *s, const swing_params_t *p, const swing_input_t *in, float dt_s)
{
    if (!isfinite(in->roll_rate_rad_s) || !isfinite(in->pitch_rate_rad_s) ||
        !isfinite(in->roll_rate_cmd_rad_s) || !isfinite(in->pitch_rate_cmd_rad_s) ||
        !isfinite(dt_s) || dt_s <= 0.0f || dt_s > 1.0f) {
        s->roll_torque_nm = 0.0f;
        s->pitch_torque_nm = 0.0f;
        s->limited = false;
        return 0.0f;
    }
    const float hp_roll = washout(&s->hp_roll_rad_s, &s->prev_roll_rad_s,
                                  in->roll_rate_rad_s - in->roll_rate_cmd_rad_s, p->washout_s, dt_s);
    const float hp_pitch = washout(&s->hp_pitch_rad_s, &s->prev_pitch_rad_s,
                                   in->pitch_rate_rad_s - in->pitch_rate_cmd_rad_s, p->washout_s,
                                   dt_s);
    s->limited = false;
    s->roll_torque_nm = damp(hp_roll, p->roll_kd, p->deadband_rad_s, p->roll_max_nm, &s->limited);
    s->pitch_torque_nm = damp(hp_pitch, p->pitch_kd, p->deadband_rad_s, p->pitch_max_nm,
                              &s->limited);
    return s->pitch_torque_nm;
}

/* Default airframe (mixer.h, pid.h): pitch stiffness k = m g l ~ 0.054 N.m/rad, inertia with
 * added mass I ~ 0.008 kg m^2, so omega ~ 2.6 rad/s (period ~2.4 s) and critical damping
 * 2 sqrt(k I) ~ 0.042 N.m s/rad. kd = 0.012 adds zeta ~ 0.3. Roll inertia is about half, so half
 * the gain. The washout (4 s, 0.25 rad/s) is a decade below the swing: ~5 deg phase at the swing,
 * while a held commanded pitch rate is forgotten within seconds. The deadband sits above gyro
 * noise; the limit leaves half the 0.03 N.m of pitch authority to the pitch loop. */
void swing_params_default(swing_params_t *p)
{
    p->pitch_kd = 0.012f;
    p->roll_kd = 0.006f;
    p->deadband_rad_s = 0.02f;
    p->washout_s = 4.0f;
    p->pitch_max_nm = 0.015f;
    p->roll_max_nm = 0.01f;
}

size_t swing_sizeof_state(void) { return sizeof(swing_state_t); }
size_t swing_sizeof_params(void) { return sizeof(swing_params_t); }
size_t swing_sizeof_input(void) { return sizeof(swing_input_t); }
