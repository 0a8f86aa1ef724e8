/* PID with derivative on measurement, conditional integration + clamp (anti-windup), output
 * limits; the onboard pitch and height (paper eq. 7) loops use it. See pid.h. */
#include "pid.h"

#include <math.h>
#include <string.h>

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

void pid_reset(pid_state_t *s)
{
    memset(s, 0, sizeof(*s));
}

float pid_update(pid_state_t *s, const pid_params_t *p, const pid_input_t *in, float dt_s)
{
    const bool rate_ok = !in->has_rate || isfinite(in->measurement_rate);
    if (!isfinite(in->setpoint) || !isfinite(in->measurement) || !isfinite(in->feedforward) ||
        !rate_ok || !isfinite(dt_s) || dt_s <= 0.0f || dt_s > 1.0f) {
        return clampf(0.0f, p->out_min, p->out_max);
    }
    const float e = in->setpoint - in->measurement;
    /* Derivative of the measurement (never of the error: no kick on a setpoint step). */
    float rate = 0.0f;
    bool have_rate = true;
    if (in->has_rate) {
        rate = in->measurement_rate;
    } else if (s->has_prev) {
        rate = (in->measurement - s->prev_meas) / dt_s;
    } else {
        have_rate = false;
    }
    if (have_rate) {
        if (p->d_tau_s > 0.0f && s->has_prev) {
            s->d_filt += dt_s / (p->d_tau_s + dt_s) * (rate - s->d_filt);
        } else {
            s->d_filt = rate;
        }
    }
    s->prev_meas = in->measurement;
    s->has_prev = true;

    const float p_term = p->kp * e;
    const float d_term = have_rate ? -p->kd * s->d_filt : 0.0f;
    const float i_max = fabsf(p->i_max);
    if (p->ki == 0.0f) {
        s->integral = 0.0f;
    } else {
        /* Conditional integration: not while saturated in the direction the error pushes. */
        const float i_new = clampf(s->integral + p->ki * e * dt_s, -i_max, i_max);
        const float trial = p_term + i_new + d_term + in->feedforward;
        const bool winding_up = (trial > p->out_max && e > 0.0f) || (trial < p->out_min && e < 0.0f);
        s->integral = winding_up ? clampf(s->integral, -i_max, i_max) : i_new;
    }
    const float raw = p_term + s->integral + d_term + in->feedforward;
    s->out = clampf(raw, p->out_min, p->out_max);
    s->saturated = s->out != raw;
    s->p_term = p_term;
    s->i_term = s->integral;
    s->d_term = d_term;
    return s->out;
}

/* Pitch: restoring stiffness of the default airframe m g l ~ 0.11 kg * 9.81 * 0.05 m ~ 0.054
 * N.m/rad, pitch inertia with added mass ~ 0.008 kg m^2. kp doubles the stiffness, kd on the
 * gyro rate adds damping (zeta ~ 0.4 with the reducer), ki removes the offset the CG pendulum
 * leaves (0.2 rad needs ~0.011 N.m); output within the 0.03 N.m the vertical rotors give. */
void pid_params_pitch_default(pid_params_t *p)
{
    p->kp = 0.05f;
    p->ki = 0.02f;
    p->kd = 0.015f;
    p->d_tau_s = 0.0f;
    p->i_max = 0.015f;
    p->out_min = -0.025f;
    p->out_max = 0.025f;
}

/* Height (paper eq. 7): effective vertical mass with added mass ~ 0.2 kg; kp 0.08 N/m gives
 * omega ~ 0.63 rad/s, kd 0.12 N/(m/s) zeta ~ 0.5 (plus drag), ki trims the residual buoyancy
 * (|i| <= 0.03 N, a quarter of the 0.12 N of lift); |output| <= 0.1 N. */
void pid_params_height_default(pid_params_t *p)
{
    p->kp = 0.08f;
    p->ki = 0.01f;
    p->kd = 0.12f;
    p->d_tau_s = 0.0f;
    p->i_max = 0.03f;
    p->out_min = -0.1f;
    p->out_max = 0.1f;
}

size_t pid_sizeof_state(void) { return sizeof(pid_state_t); }
size_t pid_sizeof_params(void) { return sizeof(pid_params_t); }
size_t pid_sizeof_input(void) { return sizeof(pid_input_t); }
