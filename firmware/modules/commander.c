/* Commander: validates what the link asks (setpoints, arming, calibration) and keeps the result
 * for the main loop. A refused setpoint is counted and never applied. */
#include "commander_state.h"

#include <math.h>
#include <string.h>

static commander_state_t cmd;
static commander_limits_t limits;

static bool within(float v, float max_abs) { return isfinite(v) && fabsf(v) <= max_abs; }

commander_result_t commander_validate(const commander_setpoint_t *sp, const commander_limits_t *lim)
{
    const float fields[] = {sp->force_x_n, sp->force_z_n, sp->torque_z_nm, sp->pitch_rad,
                            sp->height_m};
    for (size_t i = 0; i < sizeof fields / sizeof fields[0]; i++) {
        if (!isfinite(fields[i])) return COMMANDER_REJECT_NOT_FINITE;
    }
    if (sp->mode != VEHICLE_MODE_HOLD && sp->mode != VEHICLE_MODE_OPERATOR &&
        sp->mode != VEHICLE_MODE_FOLLOWER) {
        return COMMANDER_REJECT_MODE;
    }
    if (!within(sp->force_x_n, lim->force_max_n) || !within(sp->force_z_n, lim->force_max_n) ||
        !within(sp->torque_z_nm, lim->torque_max_nm) || !within(sp->pitch_rad, lim->pitch_max_rad) ||
        sp->height_m < 0.0f || sp->height_m > lim->height_max_m) {
        return COMMANDER_REJECT_RANGE;
    }
    return COMMANDER_OK;
}

void commander_reset(void)
{
    memset(&cmd, 0, sizeof cmd);
    cmd.sp.mode = VEHICLE_MODE_HOLD;
}

commander_state_t *commander_state(void) { return &cmd; }
vehicle_mode_t commander_requested_mode(void) { return cmd.sp.mode; }
void commander_set_limits(const commander_limits_t *lim) { limits = *lim; }

void commander_count_rejected_setpoint(void)
{
    if (cmd.setpoints_rejected < UINT16_MAX) cmd.setpoints_rejected++;
}

commander_result_t commander_setpoint(const commander_setpoint_t *sp, uint64_t now_us)
{
    commander_result_t r = commander_validate(sp, &limits);
    if (r != COMMANDER_OK) {
        commander_count_rejected_setpoint();
        return r;
    }
    cmd.sp = *sp;
    cmd.last_setpoint_us = now_us;
    cmd.have_setpoint = true;
    return COMMANDER_OK;
}

void commander_link_activity(uint64_t now_us)
{
    cmd.last_link_us = now_us;
    cmd.have_link = true;
}

bool commander_arm(bool arm, uint64_t now_us)
{
    if (arm) {
        if (cmd.cal_running || cmd.cal_requested) return false;
        if (!cmd.armed) {
            cmd.armed = true;
            cmd.armed_since_us = now_us;
            cmd.have_setpoint = false;
            cmd.sp.mode = VEHICLE_MODE_HOLD;   /* fly nothing old: wait for a fresh setpoint */
        }
        return true;
    }
    cmd.armed = false;
    return true;
}

bool commander_force_disarm(void)
{
    bool was = cmd.armed;
    cmd.armed = false;
    return was;
}

bool commander_calibrate_gyro(uint64_t now_us)
{
    (void)now_us;
    if (cmd.armed || cmd.cal_running) return false;
    cmd.cal_requested = true;
    return true;
}
