/* Failsafe pure step (see failsafe.h). Times compare wrap-safely as differences of uint64 us. */
#include "failsafe.h"

#include <stddef.h>

static float seconds_since(uint64_t now_us, uint64_t then_us)
{
    return now_us >= then_us ? (float)(now_us - then_us) * 1e-6f : 0.0f;
}

static uint64_t later(uint64_t a, uint64_t b) { return a > b ? a : b; }

void failsafe_reset(failsafe_state_t *s)
{
    s->flags = 0;
    s->action = FAILSAFE_ACTION_NONE;
    s->descent_start_us = 0;
    s->battery_low_since_us = 0;
    s->overrun_us = 0;
    s->battery_low_run = false;
    s->descending = false;
}

static uint16_t battery_flag(failsafe_state_t *s, const failsafe_params_t *p,
                             const failsafe_inputs_t *in, uint64_t now_us)
{
    bool was = (s->flags & FAILSAFE_LOW_BATTERY) != 0;
    if (p->battery_low_v <= 0.0f || !(in->battery_v >= 0.0f)) {
        s->battery_low_run = false;
        return 0;
    }
    if (in->battery_v < p->battery_low_v) {
        if (!s->battery_low_run) {
            s->battery_low_run = true;
            s->battery_low_since_us = now_us;
        }
        if (was || seconds_since(now_us, s->battery_low_since_us) >= p->battery_debounce_s) {
            return FAILSAFE_LOW_BATTERY;
        }
        return 0;
    }
    s->battery_low_run = false;
    /* hysteresis: between low and low + hyst the flag keeps its state */
    if (was && in->battery_v < p->battery_low_v + p->battery_hyst_v) return FAILSAFE_LOW_BATTERY;
    return 0;
}

uint16_t failsafe_update(failsafe_state_t *s, const failsafe_params_t *p,
                         const failsafe_inputs_t *in, uint64_t now_us)
{
    uint16_t flags = 0;

    if (in->overrun) s->overrun_us = now_us;
    if (s->overrun_us != 0 && seconds_since(now_us, s->overrun_us) < p->overrun_hold_s) {
        flags |= FAILSAFE_LOOP_OVERRUN;
    }
    flags |= battery_flag(s, p, in, now_us);
    if (in->armed && !in->height_ok) flags |= FAILSAFE_ESTIMATOR;

    failsafe_action_t action = FAILSAFE_ACTION_NONE;
    if (in->armed) {
        /* Both timers start no earlier than arming: a blimp armed a second ago is not late. */
        uint64_t sp_ref = in->have_setpoint ? later(in->last_setpoint_us, in->armed_since_us)
                                            : in->armed_since_us;
        uint64_t link_ref = in->have_link ? later(in->last_link_us, in->armed_since_us)
                                          : in->armed_since_us;
        if (seconds_since(now_us, sp_ref) >= p->setpoint_timeout_s) {
            flags |= FAILSAFE_SETPOINT_TIMEOUT;
            action = FAILSAFE_ACTION_HOLD;
        }
        if (seconds_since(now_us, link_ref) >= p->link_timeout_s) {
            flags |= FAILSAFE_LINK_LOST;
            if (!s->descending) {
                s->descending = true;
                s->descent_start_us = now_us;
            }
            action = FAILSAFE_ACTION_DESCEND;
            bool low = in->height_ok && in->height_m <= p->land_height_m;
            bool too_long = seconds_since(now_us, s->descent_start_us) >= p->descent_max_s;
            if (low || too_long) action = FAILSAFE_ACTION_DISARM;
        } else {
            s->descending = false;
        }
    } else {
        s->descending = false;
    }

    uint16_t changed = (uint16_t)(flags ^ s->flags);
    s->flags = flags;
    s->action = action;
    return changed;
}

const char *failsafe_flag_name(uint16_t bit)
{
    switch (bit) {
    case FAILSAFE_SETPOINT_TIMEOUT: return "setpoint timeout";
    case FAILSAFE_LINK_LOST: return "link lost";
    case FAILSAFE_LOW_BATTERY: return "low battery";
    case FAILSAFE_LOOP_OVERRUN: return "loop overrun";
    case FAILSAFE_ESTIMATOR: return "estimator unhealthy";
    default: return "unknown";
    }
}

size_t failsafe_sizeof_params(void) { return sizeof(failsafe_params_t); }
size_t failsafe_sizeof_inputs(void) { return sizeof(failsafe_inputs_t); }
size_t failsafe_sizeof_state(void) { return sizeof(failsafe_state_t); }
