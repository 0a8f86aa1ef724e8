/* SITL board, hal/clock.h: simulated time, set by the simulator before each tick (lockstep). */
#include "hal/clock.h"

#include "sitl_state.h"

uint64_t hal_time_us(void) { return sitl.now_us; }
