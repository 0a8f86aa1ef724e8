/* The main loop (fw.h): one iteration reads the sensors, estimates, serves the link, runs the
 * failsafe and the controllers, mixes and writes the rotors, then publishes the vehicle snapshot.
 * Parameters are copied into the pure steps' structs whenever params_generation() moves. */
#include "fw.h"

#include <stdio.h>
#include <string.h>

#include "commander_state.h"
#include "control.h"
#include "estimator.h"
#include "failsafe.h"
#include "hal/battery.h"
#include "hal/clock.h"
#include "hal/rotors.h"
#include "hil.h"
#include "link.h"
#include "params.h"
#include "vehicle_write.h"

static struct {
    estimator_params_t est_p;
    control_params_t ctl_p;
    failsafe_params_t fs_p;
    estimator_t est;
    control_state_t ctl;
    failsafe_state_t fs;
    uint32_t params_gen;
    uint32_t period_us;
    uint64_t last_us;
    bool started;
    hal_sensor_fault_t imu_fault, alt_fault;   /* as last reported by STATUSTEXT */
} fw;

static void load_params(void)
{
    estimator_params_t *e = &fw.est_p;
    e->att.kp = param_get(PARAM_ATT_KP);
    e->att.ki = param_get(PARAM_ATT_KI);
    e->att.acc_tol_m_s2 = param_get(PARAM_ATT_ACC_TOL);
    e->att.bias_max_rad_s = param_get(PARAM_ATT_BIAS_MAX);
    e->att.acc_timeout_s = param_get(PARAM_ATT_ACC_TIMEOUT);
    e->gyro_cal.samples_needed = (uint32_t)param_get_i(PARAM_ATT_CAL_SAMPLES);
    e->gyro_cal.gyro_tol_rad_s = param_get(PARAM_ATT_CAL_GYR_TOL);
    e->gyro_cal.acc_tol_m_s2 = param_get(PARAM_ATT_CAL_ACC_TOL);
    e->alt.range_min_m = param_get(PARAM_ALT_RNG_MIN);
    e->alt.range_max_m = param_get(PARAM_ALT_RNG_MAX);
    e->alt.tilt_max_rad = param_get(PARAM_ALT_TILT_MAX);
    e->alt.range_noise_m = param_get(PARAM_ALT_RNG_NOISE);
    e->alt.acc_noise = param_get(PARAM_ALT_ACC_NOISE);
    e->alt.bias_noise = param_get(PARAM_ALT_BIAS_NOISE);
    e->alt.bias_max_m_s2 = param_get(PARAM_ALT_BIAS_MAX);
    e->alt.gate_sigma = param_get(PARAM_ALT_GATE);
    e->alt.timeout_s = param_get(PARAM_ALT_TIMEOUT);
    e->alt.reject_reset_s = param_get(PARAM_ALT_REJ_RESET);
    e->alt.stuck_time_s = param_get(PARAM_ALT_STUCK_TIME);
    e->alt.stuck_move_m = param_get(PARAM_ALT_STUCK_MOVE);
    e->alt.stuck_eps_m = param_get(PARAM_ALT_STUCK_EPS);

    control_params_t *c = &fw.ctl_p;
    pid_params_pitch_default(&c->pitch);   /* the D filter constant has no parameter */
    c->pitch.kp = param_get(PARAM_PIT_KP);
    c->pitch.ki = param_get(PARAM_PIT_KI);
    c->pitch.kd = param_get(PARAM_PIT_KD);
    c->pitch.i_max = param_get(PARAM_PIT_I_MAX);
    c->pitch.out_max = param_get(PARAM_PIT_OUT_MAX);
    c->pitch.out_min = -c->pitch.out_max;
    pid_params_height_default(&c->height);
    c->height.kp = param_get(PARAM_HGT_KP);
    c->height.ki = param_get(PARAM_HGT_KI);
    c->height.kd = param_get(PARAM_HGT_KD);
    c->height.i_max = param_get(PARAM_HGT_I_MAX);
    c->height.out_max = param_get(PARAM_HGT_OUT_MAX);
    c->height.out_min = -c->height.out_max;
    c->swing.pitch_kd = param_get(PARAM_SWG_PITCH_KD);
    c->swing.roll_kd = param_get(PARAM_SWG_ROLL_KD);
    c->swing.deadband_rad_s = param_get(PARAM_SWG_DEADBAND);
    c->swing.washout_s = param_get(PARAM_SWG_WASHOUT);
    c->swing.pitch_max_nm = param_get(PARAM_SWG_PITCH_MAX);
    c->swing.roll_max_nm = param_get(PARAM_SWG_ROLL_MAX);
    static const param_id_t mix_ids[HAL_ROTOR_COUNT][MIXER_WRENCH_COUNT] = {
        {PARAM_MIX_LEFT_FX, PARAM_MIX_LEFT_FZ, PARAM_MIX_LEFT_YAW, PARAM_MIX_LEFT_PITCH},
        {PARAM_MIX_RIGHT_FX, PARAM_MIX_RIGHT_FZ, PARAM_MIX_RIGHT_YAW, PARAM_MIX_RIGHT_PITCH},
        {PARAM_MIX_FRONT_FX, PARAM_MIX_FRONT_FZ, PARAM_MIX_FRONT_YAW, PARAM_MIX_FRONT_PITCH},
        {PARAM_MIX_REAR_FX, PARAM_MIX_REAR_FZ, PARAM_MIX_REAR_YAW, PARAM_MIX_REAR_PITCH},
    };
    for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
        for (int k = 0; k < MIXER_WRENCH_COUNT; k++) c->mixer.m[r][k] = param_get(mix_ids[r][k]);
        c->mixer.out_min[r] = param_get(PARAM_MIX_OUT_MIN);
        c->mixer.out_max[r] = param_get(PARAM_MIX_OUT_MAX);
    }
    c->descent_rate_m_s = param_get(PARAM_FS_DESCENT_RATE);

    failsafe_params_t *f = &fw.fs_p;
    f->setpoint_timeout_s = param_get(PARAM_FS_SP_TIMEOUT);
    f->link_timeout_s = param_get(PARAM_FS_LINK_TIMEOUT);
    f->land_height_m = param_get(PARAM_FS_LAND_HEIGHT);
    f->descent_max_s = param_get(PARAM_FS_DESCENT_MAX);
    f->battery_low_v = param_get(PARAM_BAT_LOW_V);
    f->battery_hyst_v = 0.1f;
    f->battery_debounce_s = 2.0f;
    f->overrun_hold_s = 1.0f;

    commander_limits_t lim = {
        .force_max_n = param_get(PARAM_SP_FORCE_MAX),
        .torque_max_nm = param_get(PARAM_SP_TORQUE_MAX),
        .pitch_max_rad = param_get(PARAM_SP_PITCH_MAX),
        .height_max_m = param_get(PARAM_SP_HEIGHT_MAX),
    };
    commander_set_limits(&lim);

    int32_t rate = param_get_i(PARAM_LOOP_RATE_HZ);
    fw.period_us = (uint32_t)(1000000 / (rate > 0 ? rate : 100));
    fw.params_gen = params_generation();
}

uint32_t fw_loop_period_us(void) { return fw.period_us; }

void fw_init(uint64_t now_us)
{
    memset(&fw, 0, sizeof fw);
    vehicle_clear();
    params_init();
    load_params();
    commander_reset();
    estimator_reset(&fw.est);
    control_reset(&fw.ctl);
    failsafe_reset(&fw.fs);
    hil_reset();
    link_init(now_us);
    fw.last_us = now_us;
}

static void report_failsafe(uint16_t changed, uint16_t flags)
{
    for (uint16_t bit = 1; bit != 0 && bit <= FAILSAFE_ESTIMATOR; bit = (uint16_t)(bit << 1)) {
        if (!(changed & bit)) continue;
        char text[50];
        bool raised = (flags & bit) != 0;
        snprintf(text, sizeof text, "failsafe %s: %s", raised ? "on" : "off",
                 failsafe_flag_name(bit));
        link_statustext(raised ? LINK_SEVERITY_CRITICAL : LINK_SEVERITY_NOTICE, text);
    }
}

/* One STATUSTEXT per change of a sensor's fault (at boot too: a sensor absent from the start). */
static void report_sensor(const char *name, hal_sensor_fault_t now, hal_sensor_fault_t *reported)
{
    if (now == *reported) return;
    char text[50];
    if (now != HAL_SENSOR_OK) snprintf(text, sizeof text, "%s fault: %s", name, estimator_fault_name(now));
    else snprintf(text, sizeof text, "%s ok", name);
    link_statustext(now != HAL_SENSOR_OK ? LINK_SEVERITY_CRITICAL : LINK_SEVERITY_NOTICE, text);
    *reported = now;
}

static void run_gyro_calibration(commander_state_t *cmd)
{
    if (cmd->cal_requested) {
        cmd->cal_requested = false;
        cmd->cal_running = estimator_start_gyro_cal(&fw.est);
        if (cmd->cal_running) link_statustext(LINK_SEVERITY_INFO, "gyro calibration: keep still");
    }
    if (fw.est.cal_state == ESTIMATOR_CAL_DONE || fw.est.cal_state == ESTIMATOR_CAL_FAILED) {
        link_statustext(fw.est.cal_state == ESTIMATOR_CAL_DONE ? LINK_SEVERITY_INFO : LINK_SEVERITY_WARNING,
                        fw.est.cal_state == ESTIMATOR_CAL_DONE ? "gyro calibration done"
                                                               : "gyro calibration failed: moved");
        fw.est.cal_state = ESTIMATOR_CAL_IDLE;
        cmd->cal_running = false;
    }
}

void fw_step(uint64_t now_us)
{
    vehicle_status_t *v = vehicle_status_mut();
    commander_state_t *cmd = commander_state();
    if (params_generation() != fw.params_gen) load_params();

    /* dt from the board's clock; a stalled or backwards clock gives one nominal period. */
    float period_s = (float)fw.period_us * 1e-6f;
    float dt_s = period_s;
    bool overrun = false;
    if (fw.started && now_us > fw.last_us) {
        uint64_t interval_us = now_us - fw.last_us;
        overrun = interval_us * 2u > (uint64_t)fw.period_us * 3u;   /* > 1.5 periods */
        dt_s = (float)interval_us * 1e-6f;
        if (dt_s > 0.1f) dt_s = 0.1f;
    }
    fw.started = true;
    fw.last_us = now_us;
    if (overrun && v->loop_overruns < UINT16_MAX) v->loop_overruns++;

    run_gyro_calibration(cmd);
    estimator_update(&fw.est, &fw.est_p, dt_s);
    uint8_t health = estimator_health(&fw.est, &fw.est_p);
    bool height_ok = (health & ALT_KF_HEALTH_HEIGHT_OK) != 0;
    bool attitude_ok = estimator_imu_ok(&fw.est, &fw.est_p);
    report_sensor("IMU", fw.est.imu_fault, &fw.imu_fault);
    report_sensor("altimeter", fw.est.alt_fault, &fw.alt_fault);

    link_update(now_us);

    failsafe_inputs_t fin = {
        .armed = cmd->armed, .armed_since_us = cmd->armed_since_us,
        .have_setpoint = cmd->have_setpoint, .last_setpoint_us = cmd->last_setpoint_us,
        .have_link = cmd->have_link, .last_link_us = cmd->last_link_us,
        .battery_v = hal_battery_voltage_v(), .overrun = overrun,
        /* ESTIMATOR: the height estimate unhealthy, or the IMU silent (a frozen attitude) */
        .height_ok = height_ok && attitude_ok, .height_m = fw.est.alt.x[0],
    };
    uint16_t changed = failsafe_update(&fw.fs, &fw.fs_p, &fin, now_us);
    report_failsafe(changed, fw.fs.flags);
    if (fw.fs.action == FAILSAFE_ACTION_DISARM && commander_force_disarm()) {
        link_statustext(LINK_SEVERITY_CRITICAL, "failsafe: disarmed");
    }

    control_input_t cin = {
        .armed = cmd->armed, .sp = cmd->sp, .failsafe = fw.fs.action,
        .pitch_rad = fw.est.att.pitch_rad, .pitch_rate_rad_s = fw.est.att.rate_rad_s[1],
        .roll_rate_rad_s = fw.est.att.rate_rad_s[0],
        .height_m = fw.est.alt.x[0], .climb_rate_m_s = fw.est.alt.x[1], .height_ok = height_ok,
        .attitude_ok = attitude_ok,
    };
    control_update(&fw.ctl, &fw.ctl_p, &cin, dt_s);
    hal_rotors_write(fw.ctl.rotor);

    v->time_us = now_us;
    v->roll_rad = fw.est.att.roll_rad;
    v->pitch_rad = fw.est.att.pitch_rad;
    v->yaw_rad = fw.est.att.yaw_rad;
    v->roll_rate_rad_s = fw.est.att.rate_rad_s[0];
    v->pitch_rate_rad_s = fw.est.att.rate_rad_s[1];
    v->yaw_rate_rad_s = fw.est.att.rate_rad_s[2];
    v->height_m = fw.est.alt.x[0];
    v->climb_rate_m_s = fw.est.alt.x[1];
    v->accel_bias_m_s2 = fw.est.alt.x[2];
    v->range_m = fw.est.range_m;
    memcpy(v->rotor, fw.ctl.rotor, sizeof v->rotor);
    v->battery_v = fin.battery_v;
    v->failsafe = fw.fs.flags;
    v->estimator_health = health;
    v->mode = cmd->armed ? fw.ctl.mode : cmd->sp.mode;
    v->armed = cmd->armed;
    v->setpoints_rejected = cmd->setpoints_rejected;
    v->loop_rate_hz = (uint16_t)(1000000u / fw.period_us);

    uint64_t end_us = hal_time_us();
    uint64_t busy_us = end_us > now_us ? end_us - now_us : 0;
    if (busy_us > UINT16_MAX) busy_us = UINT16_MAX;
    if (busy_us > v->loop_time_max_us) v->loop_time_max_us = (uint16_t)busy_us;
    if (busy_us > fw.period_us && v->loop_overruns < UINT16_MAX) v->loop_overruns++;
}
