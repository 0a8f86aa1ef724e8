/* Control module (see control.h). Wrench order is the mixer's: forward force, vertical force
 * (body z, down positive), yaw torque, pitch torque. */
#include "control.h"

#include <string.h>

/* All zeros but the mode: the loops' and the swing reducer's reset states are zeros (pid.h,
 * swing.h), so they are reset with the rest, the rotor outputs too (a disarmed blimp does this
 * every iteration). */
void control_reset(control_state_t *s)
{
    memset(s, 0, sizeof *s);
    s->mode = VEHICLE_MODE_HOLD;
}

/* Upward force [N] from the height loop toward target_m. */
static float height_loop(control_state_t *s, const control_params_t *p, const control_input_t *in,
                         float target_m, float dt_s)
{
    if (!in->height_ok) {
        pid_reset(&s->height);
        return 0.0f;
    }
    pid_input_t h = {.setpoint = target_m, .measurement = in->height_m,
                     .measurement_rate = in->climb_rate_m_s, .has_rate = true};
    return pid_update(&s->height, &p->height, &h, dt_s);
}

void control_update(control_state_t *s, const control_params_t *p, const control_input_t *in,
                    float dt_s)
{
    if (!in->armed || in->failsafe == FAILSAFE_ACTION_DISARM) {
        control_reset(s); /* rotor outputs zero */
        return;
    }

    vehicle_mode_t mode = in->sp.mode;
    if (in->failsafe == FAILSAFE_ACTION_HOLD || in->failsafe == FAILSAFE_ACTION_DESCEND) {
        mode = VEHICLE_MODE_HOLD;
    }
    if (mode != VEHICLE_MODE_HOLD) s->holding = false;
    if (mode == VEHICLE_MODE_HOLD && !s->holding && in->height_ok) {
        s->hold_height_m = in->height_m;   /* hold where we are when the hold begins */
        s->holding = true;
    }
    if (in->failsafe == FAILSAFE_ACTION_DESCEND && s->holding) {
        s->hold_height_m -= p->descent_rate_m_s * dt_s;
        if (s->hold_height_m < 0.0f) s->hold_height_m = 0.0f;
    }
    if (mode != s->mode) {
        pid_reset(&s->height);   /* a new mode starts its loops fresh, no bump from old state */
        pid_reset(&s->pitch);
        s->mode = mode;
    }

    float fx = 0.0f, fz = 0.0f, yaw = 0.0f, pitch_target = 0.0f;
    switch (mode) {
    case VEHICLE_MODE_OPERATOR:
        fx = in->sp.force_x_n;
        fz = in->sp.force_z_n;
        yaw = in->sp.torque_z_nm;
        break;
    case VEHICLE_MODE_FOLLOWER:
        fx = in->sp.force_x_n;
        yaw = in->sp.torque_z_nm;
        pitch_target = in->sp.pitch_rad;
        fz = -height_loop(s, p, in, in->sp.height_m, dt_s);
        break;
    case VEHICLE_MODE_HOLD:
    default:
        fz = s->holding ? -height_loop(s, p, in, s->hold_height_m, dt_s) : 0.0f;
        break;
    }

    float pitch_torque = 0.0f;
    if (in->attitude_ok) {
        pid_input_t pit = {.setpoint = pitch_target, .measurement = in->pitch_rad,
                           .measurement_rate = in->pitch_rate_rad_s, .has_rate = true};
        pitch_torque = pid_update(&s->pitch, &p->pitch, &pit, dt_s);
        swing_input_t sw = {.roll_rate_rad_s = in->roll_rate_rad_s,
                            .pitch_rate_rad_s = in->pitch_rate_rad_s};
        pitch_torque += swing_update(&s->swing, &p->swing, &sw, dt_s);
    } else {   /* frozen attitude and rates would hold a stale torque: leave pitch alone */
        pid_reset(&s->pitch);
        swing_reset(&s->swing);
    }

    s->wrench[MIXER_FX] = fx;
    s->wrench[MIXER_FZ] = fz;
    s->wrench[MIXER_YAW] = yaw;
    s->wrench[MIXER_PITCH] = pitch_torque;
    mixer_apply(&p->mixer, s->wrench, s->rotor, &s->mix);
}
