/* The vehicle's state as the rest of the firmware sees it: one snapshot, written by the main loop
 * after each iteration, read by the link for telemetry. Units on every field. */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal/rotors.h"

typedef enum {
    VEHICLE_MODE_HOLD = 0,      /* = BLIMP_SETPOINT_MODE_HOLD */
    VEHICLE_MODE_OPERATOR = 1,  /* = BLIMP_SETPOINT_MODE_OPERATOR */
    VEHICLE_MODE_FOLLOWER = 2,  /* = BLIMP_SETPOINT_MODE_FOLLOWER */
} vehicle_mode_t;

typedef struct {
    uint64_t time_us;            /* [us] time of this snapshot */
    float roll_rad, pitch_rad, yaw_rad;                      /* [rad] FRD relative to NED */
    float roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s; /* [rad/s] bias-corrected */
    float height_m;              /* [m] above the floor, positive up */
    float climb_rate_m_s;        /* [m/s] positive up */
    float accel_bias_m_s2;       /* [m/s^2] vertical accelerometer bias estimate */
    float range_m;               /* [m] latest raw altimeter range (for DISTANCE_SENSOR) */
    float rotor[HAL_ROTOR_COUNT];/* [-1, 1] rotor commands after the mixer */
    float battery_v;             /* [V] negative when unknown */
    uint16_t failsafe;           /* BLIMP_FAILSAFE_* bits */
    uint8_t estimator_health;    /* BLIMP_ESTIMATOR_* bits */
    vehicle_mode_t mode;         /* mode in force */
    bool armed;
    uint16_t loop_time_max_us;   /* [us] longest iteration since telemetry last reset it */
    uint16_t loop_overruns;      /* iterations over their period since boot (saturates) */
    uint16_t setpoints_rejected; /* setpoints refused since boot (saturates) */
    uint16_t loop_rate_hz;       /* [Hz] configured loop rate */
} vehicle_status_t;

const vehicle_status_t *vehicle_status(void);
/* Telemetry calls this after sending BLIMP_STATE: restarts the loop_time_max_us window. */
void vehicle_reset_loop_time_max(void);
/* Layout guard for the ctypes mirror in tests. */
size_t vehicle_sizeof_status(void);
