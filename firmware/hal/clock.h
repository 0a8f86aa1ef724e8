/* HAL: the monotonic clock. Only the main loop reads it; every filter, controller and the failsafe get
 * time passed in (DESIGN.md contract 3). */
#pragma once
#include <stdint.h>

/* [us] monotonic time since boot. */
uint64_t hal_time_us(void);
