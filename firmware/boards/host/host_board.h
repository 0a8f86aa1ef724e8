/* The host board: the HAL implemented over plain memory, so that tests (pytest through ctypes,
 * plain C programs) drive the portable firmware with exact inputs and read its outputs. Every
 * function here is for the test harness only; the firmware itself sees only firmware/hal/. */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal/altimeter.h"
#include "hal/imu.h"
#include "hal/rotors.h"
#include "hal/serial.h"
#include "hal/storage.h"

#define HOST_SERIAL_BUF 8192u

void host_board_reset(void);                 /* clears everything, storage included */
void host_set_time_us(uint64_t now_us);
void host_set_imu(const float gyro_rad_s[3], const float accel_m_s2[3], bool ok);
void host_set_altimeter(float range_m, bool valid); /* one new reading, taken at the current time */
void host_set_battery_v(float volts);
/* Bytes the ground station sends to the blimp on a port; returns how many fit. */
size_t host_serial_inject(uint8_t port, const uint8_t *buf, size_t len);
/* Bytes the blimp sent on a port since the last call; returns the count copied (up to max). */
size_t host_serial_take(uint8_t port, uint8_t *buf, size_t max);
void host_rotors_get(float out[HAL_ROTOR_COUNT]);
uint32_t host_reboot_requests(void);
/* Storage access for tests: raw slot bytes, and fault injection. */
size_t host_storage_raw(hal_storage_slot_t slot, uint8_t *buf, size_t max);
void host_storage_corrupt(hal_storage_slot_t slot, size_t offset, uint8_t xor_mask);
void host_storage_fail_writes(bool fail);
