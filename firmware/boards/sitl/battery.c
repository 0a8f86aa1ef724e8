/* SITL board, hal/battery.h: the simulated battery's terminal voltage. */
#include "hal/battery.h"

#include "sitl_state.h"

float hal_battery_voltage_v(void) { return sitl.battery_v; }
