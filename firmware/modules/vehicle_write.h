/* Write access to the vehicle snapshot, for the main loop only. */
#pragma once
#include "vehicle.h"

vehicle_status_t *vehicle_status_mut(void);
void vehicle_clear(void);
