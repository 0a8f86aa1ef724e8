/* STM32F405 board: the TDK ICM-42688-P on SPI1 (DS-000347: 14.1 SPI, read = bit 7 of the first byte,
 * auto-increment; 15 register map bank 0: DEVICE_CONFIG 0x11 soft reset (1 ms before the next
 * access), INT_STATUS 0x2D DATA_RDY bit 3 (cleared on read), ACCEL_DATA_X1 0x1F .. GYRO_DATA_Z0
 * 0x2A big-endian, PWR_MGMT0 0x4E, GYRO_CONFIG0 0x4F, ACCEL_CONFIG0 0x50, WHO_AM_I 0x75 = 0x47).
 * Configured for +-500 dps (65.5 LSB/dps), +-4 g (8192 LSB/g), 1 kHz, both in low-noise mode. */
#include <string.h>

#include "imu_driver.h"

#define ICM_WHO_AM_I 0x75u
#define ICM_WHO_AM_I_VALUE 0x47u
#define ICM_DEVICE_CONFIG 0x11u
#define ICM_INT_STATUS 0x2Du
#define ICM_DATA_RDY (1u << 3)
#define ICM_ACCEL_DATA_X1 0x1Fu
#define ICM_PWR_MGMT0 0x4Eu
#define ICM_GYRO_CONFIG0 0x4Fu
#define ICM_ACCEL_CONFIG0 0x50u
#define ICM_READ 0x80u
#define ICM_RESET_US 1000u        /* soft reset: 1 ms before the next register access */
#define ICM_STARTUP_US 50000u     /* gyro start-up from sleep: 30 ms typical (datasheet table 1) */

static board_bus_t icm_read(uint8_t reg, uint8_t *buf, uint32_t len)
{
    uint8_t tx[13] = {(uint8_t)(reg | ICM_READ)}, rx[13];
    if (len > sizeof tx - 1u) return BOARD_BUS_TIMEOUT;
    board_bus_t r = board_spi_xfer(BOARD_SPI_IMU, tx, rx, len + 1u);
    memcpy(buf, rx + 1, len);
    return r;
}

static board_bus_t icm_write(uint8_t reg, uint8_t value)
{
    const uint8_t tx[2] = {reg, value};
    return board_spi_xfer(BOARD_SPI_IMU, tx, 0, 2);
}

static hal_sensor_fault_t icm_init(void)
{
    uint8_t who = 0;
    if (icm_read(ICM_WHO_AM_I, &who, 1) != BOARD_BUS_OK) return HAL_SENSOR_BUS_TIMEOUT;
    hal_sensor_fault_t f = imu_id_fault(who, ICM_WHO_AM_I_VALUE);
    if (f != HAL_SENSOR_OK) return f;   /* nothing written to a chip that is not ours */
    if (icm_write(ICM_DEVICE_CONFIG, 0x01u) != BOARD_BUS_OK) return HAL_SENSOR_BUS_TIMEOUT;
    board_delay_us(ICM_RESET_US);
    if (icm_read(ICM_WHO_AM_I, &who, 1) != BOARD_BUS_OK) return HAL_SENSOR_BUS_TIMEOUT;
    if ((f = imu_id_fault(who, ICM_WHO_AM_I_VALUE)) != HAL_SENSOR_OK) return f;
    if (icm_write(ICM_GYRO_CONFIG0, (2u << 5) | 6u) != BOARD_BUS_OK ||    /* +-500 dps, 1 kHz */
        icm_write(ICM_ACCEL_CONFIG0, (2u << 5) | 6u) != BOARD_BUS_OK ||   /* +-4 g, 1 kHz */
        icm_write(ICM_PWR_MGMT0, 0x0Fu) != BOARD_BUS_OK)                  /* gyro + accel low noise */
        return HAL_SENSOR_BUS_TIMEOUT;
    board_delay_us(ICM_STARTUP_US);
    return HAL_SENSOR_OK;
}

static int16_t be16(const uint8_t *p) { return (int16_t)(uint16_t)((uint16_t)(p[0] << 8) | p[1]); }

static board_bus_t icm_sample(bool *ready, int16_t raw[6])
{
    uint8_t status = 0, d[12];
    board_bus_t r = icm_read(ICM_INT_STATUS, &status, 1);
    if (r == BOARD_BUS_OK && status == 0xFFu) r = BOARD_BUS_NACK;   /* bit 7 is reserved (0): MISO floats high, nobody there */
    *ready = r == BOARD_BUS_OK && (status & ICM_DATA_RDY);
    if (!*ready) return r;
    r = icm_read(ICM_ACCEL_DATA_X1, d, sizeof d);
    for (int k = 0; k < 6; k++) raw[k] = be16(&d[2 * k]);
    return r;
}

const imu_driver_t imu_icm42688 = {
    .name = "ICM-42688-P",
    .init = icm_init,
    .read = icm_sample,
    .accel_m_s2_per_count = 9.80665f / 8192.0f,
    .gyro_rad_s_per_count = 3.14159265f / 180.0f / 65.5f,
};
