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
