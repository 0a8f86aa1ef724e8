/* The vehicle snapshot (see vehicle.h): written by the main loop, read by telemetry. */
#include "vehicle.h"

#include <string.h>

#include "vehicle_write.h"

static vehicle_status_t status;

const vehicle_status_t *vehicle_status(void) { return &status; }
vehicle_status_t *vehicle_status_mut(void) { return &status; }
void vehicle_reset_loop_time_max(void) { status.loop_time_max_us = 0; }
void vehicle_clear(void) { memset(&status, 0, sizeof status); status.battery_v = -1.0f; }
size_t vehicle_sizeof_status(void) { return sizeof(vehicle_status_t); }
