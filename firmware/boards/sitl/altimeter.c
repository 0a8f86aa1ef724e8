/* SITL board, hal/altimeter.h: the simulator's latest laser range, reported once as new. */
#include "hal/altimeter.h"

#include "sitl_state.h"

bool hal_altimeter_read(hal_altimeter_sample_t *out)
{
    if (!sitl.alt_new) return false;
    sitl.alt_new = false;
    *out = sitl.alt;
    return true;
}

/* The simulated altimeter never fails on a bus (its invalid readings come as valid = false). */
hal_sensor_fault_t hal_altimeter_fault(void) { return HAL_SENSOR_OK; }
