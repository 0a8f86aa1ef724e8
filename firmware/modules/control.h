/* Control module: the setpoint modes (HOLD, OPERATOR for the leader, FOLLOWER whose outer loops
 * run on the ground station, paper eqs 5-8), the onboard pitch loop and height loop (eq 7), the
 * swing reducer, and the mixer with its saturation priorities. A pure step: state, params,
 * inputs, dt in; rotor commands out (DESIGN.md contract 3). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "commander.h"
#include "failsafe.h"
#include "lib/mixer.h"
#include "lib/pid.h"
#include "lib/swing.h"

typedef struct {
    pid_params_t pitch;        /* pitch target [rad] -> pitch torque [N.m] */
    pid_params_t height;       /* height target [m] -> upward force [N] (eq 7) */
    swing_params_t swing;
    mixer_params_t mixer;
    float descent_rate_m_s;    /* [m/s] link-loss descent speed (FS_DESCENT_RATE) */
} control_params_t;

typedef struct {
    bool armed;
    commander_setpoint_t sp;   /* the last valid setpoint (mode included) */
    failsafe_action_t failsafe;/* overrides the setpoint when not NONE */
    float pitch_rad, pitch_rate_rad_s, roll_rate_rad_s; /* attitude estimate */
    float height_m, climb_rate_m_s;                     /* altitude estimate (up positive) */
    bool height_ok;
    bool attitude_ok;          /* false (IMU fault): no pitch torque, neither loop nor swing damping */
} control_input_t;

typedef struct {
    pid_state_t pitch, height;
    swing_state_t swing;
    vehicle_mode_t mode;        /* mode in force after failsafe */
    float hold_height_m;        /* [m] target of HOLD / the descent */
    bool holding;               /* hold_height_m was captured for the current hold */
    float wrench[MIXER_WRENCH_COUNT];  /* [N, N.m] requested before the mixer */
    mixer_status_t mix;
    float rotor[HAL_ROTOR_COUNT];      /* [-1, 1] outputs */
} control_state_t;

void control_reset(control_state_t *s);
void control_update(control_state_t *s, const control_params_t *p, const control_input_t *in,
                    float dt_s);
