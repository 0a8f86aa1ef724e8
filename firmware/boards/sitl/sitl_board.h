/* The SITL board: the HAL over memory, driven by the simulator (sitl/firmware.py through ctypes).
 * One call per main-loop tick hands in the sensor samples, runs fw_step and hands back the rotor
 * commands; serial bytes go in and out through the radio model. Storage lives in memory or, after
 * sitl_storage_dir(), in one file per slot. The firmware itself sees only firmware/hal/. */
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "hal/rotors.h"
#include "hal/serial.h"
#include "hal/storage.h"

#define SITL_SERIAL_BUF 16384u

/* Layout of the float arrays exchanged by sitl_step (indices). */
enum {
    SITL_IN_GYRO = 0,      /* [rad/s] x3, body FRD */
    SITL_IN_ACCEL = 3,     /* [m/s^2] x3, body FRD specific force */
    SITL_IN_RANGE = 6,     /* [m] altimeter range along body +z */
    SITL_IN_BATTERY = 7,   /* [V] battery voltage, negative: no reading */
    SITL_IN_IMU_NEW = 8,   /* 1: the gyro/accel values are a new sample */
    SITL_IN_ALT_NEW = 9,   /* 1: the range is a new reading */
    SITL_IN_ALT_VALID = 10,/* 1: the new reading is valid */
    SITL_IN_COUNT = 11
};
enum {
    SITL_OUT_ROTOR = 0,       /* [-1, 1] x4, after the board's clamp */
    SITL_OUT_TX_RADIO = 4,    /* bytes waiting on port 0 */
    SITL_OUT_TX_WIRED = 5,    /* bytes waiting on port 1 */
    SITL_OUT_REBOOTS = 6,     /* reboot requests since reset */
    SITL_OUT_COUNT = 7
};

/* Clears the board (sensors, FIFOs, rotors, in-memory storage); keeps the storage folder. */
void sitl_board_reset(void);
/* Keep storage slots in files <dir>/slot<k>.bin (written atomically); "" or NULL: in memory.
 * Returns 0 on success, -1 if the path is too long. */
int sitl_storage_dir(const char *dir);
/* Boot at simulator time now_us: board time (hal_time_us) restarts from 0, then fw_init(0).
 * Every time below is simulator time; the board converts it to time since boot. */
void sitl_boot(uint64_t now_us);
/* Reboot (after hal_system_reboot): clears everything but storage, then boots at now_us. */
void sitl_reboot(uint64_t now_us);
/* One main-loop tick at now_us: take the inputs (samples stamped with their times), run fw_step,
 * fill the outputs. */
void sitl_step(uint64_t now_us, const float in[SITL_IN_COUNT], uint64_t imu_time_us,
               uint64_t alt_time_us, float out[SITL_OUT_COUNT]);
/* Bytes arriving from the ground station on a port; returns how many fit. */
size_t sitl_serial_inject(uint8_t port, const uint8_t *buf, size_t len);
/* Bytes the firmware sent on a port since the last call (up to max); returns the count. */
size_t sitl_serial_take(uint8_t port, uint8_t *buf, size_t max);
/* [us] main-loop period the firmware asks for (fw_loop_period_us). */
uint32_t sitl_loop_period_us(void);
