/* Failsafe: the pure step that decides what the blimp does when its inputs go bad (issue 3,
 * DESIGN.md "failsafe"). No valid setpoint for FS_SP_TIMEOUT -> hold height, zero forward force;
 * no ground-station message for FS_LINK_TIMEOUT -> slow descent, then disarm; low battery ->
 * flag (and report); main-loop overrun -> flag for a second; unhealthy height estimate -> flag.
 * failsafe_update returns the bits that changed so the caller reports every transition. */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Flag bits; equal to BLIMP_FAILSAFE_* of mavlink_dialect/blimp.xml. */
#define FAILSAFE_SETPOINT_TIMEOUT 0x01u
#define FAILSAFE_LINK_LOST 0x02u
#define FAILSAFE_LOW_BATTERY 0x04u
#define FAILSAFE_LOOP_OVERRUN 0x08u
#define FAILSAFE_ESTIMATOR 0x10u

typedef enum {
    FAILSAFE_ACTION_NONE = 0,  /* fly the setpoint */
    FAILSAFE_ACTION_HOLD,      /* hold height, zero forward force and yaw torque */
    FAILSAFE_ACTION_DESCEND,   /* descend at descent_rate, then disarm */
    FAILSAFE_ACTION_DISARM,    /* stop the rotors now */
} failsafe_action_t;

typedef struct {
    float setpoint_timeout_s;  /* FS_SP_TIMEOUT */
    float link_timeout_s;      /* FS_LINK_TIMEOUT */
    float land_height_m;       /* FS_LAND_HEIGHT: descent disarms below this height */
    float descent_max_s;       /* FS_DESCENT_MAX: descent disarms after this long in any case */
    float battery_low_v;       /* BAT_LOW_V (0 disables) */
    float battery_hyst_v;      /* [V] the flag clears only above battery_low_v + this */
    float battery_debounce_s;  /* [s] voltage must stay low this long to raise the flag */
    float overrun_hold_s;      /* [s] the overrun flag stays up this long after an overrun */
} failsafe_params_t;

typedef struct {
    bool armed;
    uint64_t armed_since_us;      /* [us] when the rotors were armed */
    bool have_setpoint;           /* a valid setpoint arrived since arming */
    uint64_t last_setpoint_us;    /* [us] time of the last valid setpoint */
    bool have_link;               /* an authenticated ground-station message arrived since boot */
    uint64_t last_link_us;        /* [us] time of the last one */
    float battery_v;              /* [V] negative when unknown */
    bool overrun;                 /* the previous main-loop iteration overran */
    bool height_ok;               /* the altitude filter reports HEIGHT_OK */
    float height_m;               /* [m] estimated height above the floor */
} failsafe_inputs_t;

typedef struct {
    uint16_t flags;               /* FAILSAFE_* bits in force */
    failsafe_action_t action;     /* what the controller must do */
    uint64_t descent_start_us;    /* [us] start of the link-loss descent */
    uint64_t battery_low_since_us;/* [us] start of the current low-voltage run */
    uint64_t overrun_us;          /* [us] time of the last overrun */
    bool battery_low_run;         /* voltage below threshold now */
    bool descending;              /* the link-loss descent has started */
} failsafe_state_t;

void failsafe_reset(failsafe_state_t *s);
/* One step at now_us. Returns the FAILSAFE_* bits that changed (raised or cleared). An
 * ACTION_DISARM is returned once: the caller disarms, and while disarmed the action is NONE. */
uint16_t failsafe_update(failsafe_state_t *s, const failsafe_params_t *p,
                         const failsafe_inputs_t *in, uint64_t now_us);
/* Layout guards for the ctypes mirrors in tests. */
size_t failsafe_sizeof_params(void);
size_t failsafe_sizeof_inputs(void);
size_t failsafe_sizeof_state(void);
/* Human-readable name of one flag bit, for STATUSTEXT. */
const char *failsafe_flag_name(uint16_t bit);
