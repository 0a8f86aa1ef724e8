/* Swing reducer: the blimp's centre of gravity hangs below its centre of buoyancy, so it swings
 * like a pendulum in pitch (and roll). The reducer damps the swing with a torque opposing the
 * swing rate: torque = -kd * deadband(washout(rate - commanded_rate)), limited. The washout
 * (first-order high-pass) and the commanded rate keep it from fighting a slow commanded pitch
 * change; the deadband keeps gyro noise off the rotors. Paper: "Swing-Reducer" (actuation layer).
 * The roll torque is returned too, although the default airframe cannot actuate it. */
#pragma once
#include <stdbool.h>
#include <stddef.h>

typedef struct {
    float pitch_kd;       /* [N.m/(rad/s)] damping gain in pitch (0 disables) */
    float roll_kd;        /* [N.m/(rad/s)] damping gain in roll (0 disables) */
    float deadband_rad_s; /* [rad/s] rates below this give no torque (output is continuous) */
    float washout_s;      /* [s] high-pass time constant (0: no washout, rate used as is) */
    float pitch_max_nm;   /* [N.m] output limit, |pitch torque| <= this */
    float roll_max_nm;    /* [N.m] output limit, |roll torque| <= this */
} swing_params_t;

typedef struct {
    float roll_rate_rad_s;       /* [rad/s] body FRD, bias-corrected (att_filter rate_rad_s[0]) */
    float pitch_rate_rad_s;      /* [rad/s] body FRD, bias-corrected (att_filter rate_rad_s[1]) */
    float roll_rate_cmd_rad_s;   /* [rad/s] rate the controller asks for (0 when none) */
    float pitch_rate_cmd_rad_s;  /* [rad/s] rate the controller asks for (0 when none) */
} swing_input_t;

typedef struct {
    float hp_roll_rad_s, hp_pitch_rad_s;     /* [rad/s] washout outputs */
    float prev_roll_rad_s, prev_pitch_rad_s; /* [rad/s] washout inputs of the previous update */
    float roll_torque_nm;                    /* [N.m] last output, roll (positive right side down) */
    float pitch_torque_nm;                   /* [N.m] last output, pitch (positive nose up) */
    bool limited;                            /* an output hit its limit on the last update */
} swing_state_t;

/* The reset state is all zeros, so a zeroed swing_state_t is a reset one (control_reset relies on it). */
void swing_reset(swing_state_t *s);

/* One step; writes the damping torques to the state (and returns the pitch torque). NaN/Inf
 * input or dt_s not in (0, 1]: outputs 0, state otherwise unchanged. */
float swing_update(swing_state_t *s, const swing_params_t *p, const swing_input_t *in, float dt_s);

/* Defaults for the default 0.8 m airframe (= firmware/params.toml SWG_*). */
void swing_params_default(swing_params_t *p);

/* Layout guards for the ctypes mirrors in tests. */
size_t swing_sizeof_state(void);
size_t swing_sizeof_params(void);
size_t swing_sizeof_input(void);
