/* PID controller: proportional on error, integral with clamp and conditional integration
 * (anti-windup), derivative on the measurement (no kick on a setpoint step) with an optional
 * first-order filter, or on a measured rate when one is given (gyro, climb rate), feed-forward,
 * output limits. The onboard pitch loop (pitch target -> pitch torque) and height loop (paper
 * eq. 7: height target -> vertical force) are instances; pid_params_pitch_default and
 * pid_params_height_default give their defaults (= firmware/params.toml PIT_*, HGT_*). */
#pragma once
#include <stdbool.h>
#include <stddef.h>

typedef struct {
    float kp;        /* [out/unit] proportional gain */
    float ki;        /* [out/(unit.s)] integral gain (0 disables the integrator) */
    float kd;        /* [out.s/unit] derivative gain, applied to -d(measurement)/dt */
    float d_tau_s;   /* [s] first-order filter on the differentiated measurement (0: none) */
    float i_max;     /* [out] integrator clamp: |integral term| <= i_max */
    float out_min;   /* [out] output limits, out_min <= out_max */
    float out_max;
} pid_params_t;

typedef struct {
    float setpoint;          /* [unit] */
    float measurement;       /* [unit] */
    float measurement_rate;  /* [unit/s] used for the D term when has_rate (e.g. gyro rate) */
    float feedforward;       /* [out] added before the limits (e.g. trim) */
    bool has_rate;           /* D from measurement_rate instead of differentiating */
} pid_input_t;

typedef struct {
    float integral;    /* [out] integral term (ki already applied, so gain changes don't bump) */
    float prev_meas;   /* [unit] measurement of the previous update */
    float d_filt;      /* [unit/s] filtered measurement derivative */
    float out;         /* [out] last output */
    float p_term, i_term, d_term; /* [out] last terms, for logs */
    bool has_prev;     /* prev_meas valid (false after reset: first update has no D kick) */
    bool saturated;    /* last output was limited */
} pid_state_t;

/* Zero the integrator and forget the previous measurement: the reset state is all zeros, so a
 * zeroed pid_state_t is a reset one (control_reset relies on it). */
void pid_reset(pid_state_t *s);

/* One step; returns the limited output. With a NaN/Inf input or dt_s not in (0, 1] the state is
 * left unchanged and the output is 0 clamped into [out_min, out_max]. Anti-windup: the integrator
 * does not grow while the output is saturated in the direction of the error, and is clamped to
 * +-i_max. */
float pid_update(pid_state_t *s, const pid_params_t *p, const pid_input_t *in, float dt_s);

/* Onboard pitch loop: pitch target [rad] -> pitch torque [N.m] (nose up positive); use the gyro
 * pitch rate as measurement_rate. Gains sized for the default 0.8 m airframe (mixer.h). */
void pid_params_pitch_default(pid_params_t *p);
/* Height loop (paper eq. 7): height target [m] -> UPWARD force [N]; the caller passes
 * force_z_n = -output to the mixer (body z is down). Use the filter's climb rate as
 * measurement_rate. */
void pid_params_height_default(pid_params_t *p);

/* Layout guards for the ctypes mirrors in tests. */
size_t pid_sizeof_state(void);
size_t pid_sizeof_params(void);
size_t pid_sizeof_input(void);
