/* The SITL board's state, shared by its HAL files (board-internal; not for the firmware). */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal/altimeter.h"
#include "hal/imu.h"
#include "sitl_board.h"

typedef struct {
    uint8_t buf[SITL_SERIAL_BUF];
    size_t head, len;      /* ring buffer: oldest byte at head */
} sitl_fifo_t;

typedef struct {
    uint64_t now_us;         /* [us] board time since boot (what hal_time_us returns) */
    uint64_t boot_us;        /* [us] simulator time of the last boot */
    hal_imu_sample_t imu;
    bool imu_new;
    hal_altimeter_sample_t alt;
    bool alt_new;
    float battery_v;
    sitl_fifo_t rx[HAL_SERIAL_PORTS];
    sitl_fifo_t tx[HAL_SERIAL_PORTS];
    float rotors[HAL_ROTOR_COUNT];
    uint32_t reboots;
    uint8_t storage[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
    size_t storage_len[HAL_STORAGE_SLOTS];
    char storage_dir[512];   /* "" : storage in memory */
} sitl_state_t;

extern sitl_state_t sitl;

size_t sitl_fifo_push(sitl_fifo_t *f, const uint8_t *buf, size_t len);
size_t sitl_fifo_pop(sitl_fifo_t *f, uint8_t *buf, size_t max);
