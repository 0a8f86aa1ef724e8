/* STM32F405 board: what imu.c needs of one IMU chip driver (imu_icm42688.c, imu_bmi088.c). A table
 * of these is probed in order at boot; imu.c does the health checks (stuck, saturated, no data,
 * bus errors) the same way for every chip. Samples are raw counts in the chip's own axes. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "board.h"
#include "hal/sensor.h"

typedef struct {
    const char *name;
    /* Probe and configure: HAL_SENSOR_OK, or why not (NO_ANSWER, WRONG_ID, BUS_TIMEOUT). */
    hal_sensor_fault_t (*init)(void);
    /* One read: *ready false when no new sample; raw = accel x y z, gyro x y z [counts].
     * BOARD_BUS_NACK stands for "nobody answers" on SPI too (a status with reserved bits set). */
    board_bus_t (*read)(bool *ready, int16_t raw[6]);
    float accel_m_s2_per_count;   /* at the range init configured */
    float gyro_rad_s_per_count;
} imu_driver_t;

extern const imu_driver_t imu_icm42688;
extern const imu_driver_t imu_bmi088;

/* WHO_AM_I / chip id answer -> fault: all zeros or ones is a bus with nobody on it. */
static inline hal_sensor_fault_t imu_id_fault(uint8_t got, uint8_t want)
{
    if (got == want) return HAL_SENSOR_OK;
    return (got == 0x00u || got == 0xFFu) ? HAL_SENSOR_NO_ANSWER : HAL_SENSOR_WRONG_ID;
}
