/* The commander's state, for the main loop (not for the link, which uses commander.h). The
 * validation of a setpoint is a pure function of the setpoint and the limits. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "commander.h"

typedef struct {
    float force_max_n;    /* SP_FORCE_MAX */
    float torque_max_nm;  /* SP_TORQUE_MAX */
    float pitch_max_rad;  /* SP_PITCH_MAX */
    float height_max_m;   /* SP_HEIGHT_MAX */
} commander_limits_t;

typedef struct {
    bool armed;
    uint64_t armed_since_us;
    bool have_setpoint;           /* since arming */
    uint64_t last_setpoint_us;
    bool have_link;               /* since boot */
    uint64_t last_link_us;
    commander_setpoint_t sp;      /* last valid setpoint (HOLD until one arrives) */
    uint16_t setpoints_rejected;  /* saturates */
    bool cal_requested;           /* the estimator should start a gyro calibration */
    bool cal_running;             /* set by the main loop while it runs */
} commander_state_t;

/* Pure: is every field finite and within the limits, and the mode known? */
commander_result_t commander_validate(const commander_setpoint_t *sp, const commander_limits_t *lim);

void commander_reset(void);
commander_state_t *commander_state(void);
void commander_set_limits(const commander_limits_t *lim);
/* The main loop disarms (failsafe) through this; returns true when it was armed. */
bool commander_force_disarm(void);
