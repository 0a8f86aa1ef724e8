/* SITL board, hal/system.h: a reboot request is counted; the simulator restarts the instance. */
#include "hal/system.h"

#include "sitl_state.h"

void hal_system_reboot(void) { sitl.reboots++; }
