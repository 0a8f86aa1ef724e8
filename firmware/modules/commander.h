/* What the link may ask of the vehicle. The link decodes and authenticates MAVLink; these
 * functions validate the content and apply it (or refuse it, counting the refusal). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "vehicle.h"

typedef struct {
    vehicle_mode_t mode;
    float force_x_n;    /* [N] body FRD x, forward */
    float force_z_n;    /* [N] body FRD z, positive down */
    float torque_z_nm;  /* [N.m] yaw, positive nose right */
    float pitch_rad;    /* [rad] pitch target, positive nose up (follower) */
    float height_m;     /* [m] height target above the floor (follower) */
} commander_setpoint_t;

typedef enum {
    COMMANDER_OK = 0,
    COMMANDER_REJECT_NOT_FINITE,  /* a field is NaN or Inf */
    COMMANDER_REJECT_RANGE,       /* a field is outside its parameter limit */
    COMMANDER_REJECT_MODE,        /* unknown mode */
} commander_result_t;

/* A setpoint from the ground station; applied only when every field is valid. */
commander_result_t commander_setpoint(const commander_setpoint_t *sp, uint64_t now_us);
/* Any authenticated message from the ground station: feeds the link-loss timer. */
void commander_link_activity(uint64_t now_us);
/* Arm or disarm; returns false when refused (e.g. arming during gyro calibration). */
bool commander_arm(bool arm, uint64_t now_us);
/* Start a gyro-bias calibration (blimp must be still); returns false when armed. */
bool commander_calibrate_gyro(uint64_t now_us);
/* The mode the last valid setpoint (or mode command) asked for; the failsafe may fly HOLD instead. */
vehicle_mode_t commander_requested_mode(void);
/* A setpoint the link refused before decoding it (e.g. unsigned on a keyed link). */
void commander_count_rejected_setpoint(void);
