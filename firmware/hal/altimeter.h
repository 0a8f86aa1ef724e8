/* HAL: the downward laser altimeter (VL53L1X class). It measures along the body z axis, so a
 * tilted blimp reads range = height / (cos(roll) cos(pitch)); the estimator corrects for tilt. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "hal/sensor.h"

typedef struct {
    float range_m;     /* [m] distance along body +z to the floor */
    uint64_t time_us;  /* [us] board time of the reading */
    bool valid;        /* false when the sensor flags the reading (no target, out of range) */
} hal_altimeter_sample_t;

/* True when a new reading arrived since the previous call (valid or not). */
bool hal_altimeter_read(hal_altimeter_sample_t *out);
/* HAL_SENSOR_OK while the altimeter delivers readings; otherwise why not. */
hal_sensor_fault_t hal_altimeter_fault(void);
