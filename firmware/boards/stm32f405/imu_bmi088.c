/* STM32F405 board: the Bosch BMI088 on SPI1, accelerometer on CSB1 (the IMU chip select) and
 * gyroscope on CSB2 (BST-BMI088-DS001: 6.1 SPI; the accelerometer answers a read with one dummy
 * byte first and starts in I2C mode until a rising edge of CSB1; 5.3 accelerometer registers:
 * ACC_CHIP_ID 0x00 = 0x1E, ACC_STATUS 0x03 drdy bit 7, ACC_X_LSB 0x12 .. 0x17 little-endian,
 * ACC_CONF 0x40, ACC_RANGE 0x41, ACC_PWR_CONF 0x7C, ACC_PWR_CTRL 0x7D, ACC_SOFTRESET 0x7E = 0xB6
 * (1 ms); 5.5 gyroscope registers: GYRO_CHIP_ID 0x00 = 0x0F, RATE_X_LSB 0x02 .. 0x07, GYRO_RANGE
 * 0x0F, GYRO_BANDWIDTH 0x10, GYRO_SOFTRESET 0x14 = 0xB6 (30 ms)). Configured for +-6 g
 * (5460.8 LSB/g), 1600 Hz, and +-500 dps (65.536 LSB/dps), 1 kHz. Written for this board after
 * the ICM-42688-P driver (issue 19); the board probes the ICM-42688-P first. */
#include <string.h>

#include "imu_driver.h"

#define ACC_CHIP_ID 0x00u
#define ACC_CHIP_ID_VALUE 0x1Eu
#define ACC_STATUS 0x03u
#define ACC_DRDY (1u << 7)
#define ACC_X_LSB 0x12u
#define ACC_CONF 0x40u
#define ACC_RANGE 0x41u
#define ACC_PWR_CONF 0x7Cu
#define ACC_PWR_CTRL 0x7Du
#define ACC_SOFTRESET 0x7Eu
#define GYRO_CHIP_ID 0x00u
#define GYRO_CHIP_ID_VALUE 0x0Fu
#define GYRO_RATE_X_LSB 0x02u
#define GYRO_RANGE 0x0Fu
#define GYRO_BANDWIDTH 0x10u
#define GYRO_SOFTRESET 0x14u
#define BMI_SOFTRESET 0xB6u
#define BMI_READ 0x80u
#define ACC_RESET_US 1000u
#define GYRO_RESET_US 30000u
#define ACC_POWER_US 50000u      /* power-up of the accelerometer to its first good sample */

static board_bus_t bmi_read(uint8_t dev, uint8_t reg, uint8_t *buf, uint32_t len)
{
    uint32_t skip = dev == BOARD_SPI_IMU ? 2u : 1u;   /* address (+ the accelerometer's dummy byte) */
    uint8_t tx[9] = {(uint8_t)(reg | BMI_READ)}, rx[9];
    if (len + skip > sizeof tx) return BOARD_BUS_TIMEOUT;
    board_bus_t r = board_spi_xfer(dev, tx, rx, len + skip);
    memcpy(buf, rx + skip, len);
    return r;
}

static board_bus_t bmi_write(uint8_t dev, uint8_t reg, uint8_t value)
{
    const uint8_t tx[2] = {reg, value};
    return board_spi_xfer(dev, tx, 0, 2);
}

static hal_sensor_fault_t bmi_init(void)
{
    uint8_t id = 0;
    /* the rising edge of CSB1 after this first (discarded) read puts the accelerometer in SPI mode */
    if (bmi_read(BOARD_SPI_IMU, ACC_CHIP_ID, &id, 1) != BOARD_BUS_OK ||
        bmi_read(BOARD_SPI_IMU, ACC_CHIP_ID, &id, 1) != BOARD_BUS_OK)
        return HAL_SENSOR_BUS_TIMEOUT;
    hal_sensor_fault_t f = imu_id_fault(id, ACC_CHIP_ID_VALUE);
    if (f != HAL_SENSOR_OK) return f;
    if (bmi_read(BOARD_SPI_IMU_GYRO, GYRO_CHIP_ID, &id, 1) != BOARD_BUS_OK) return HAL_SENSOR_BUS_TIMEOUT;
    if ((f = imu_id_fault(id, GYRO_CHIP_ID_VALUE)) != HAL_SENSOR_OK) return f;

    if (bmi_write(BOARD_SPI_IMU, ACC_SOFTRESET, BMI_SOFTRESET) != BOARD_BUS_OK ||
        bmi_write(BOARD_SPI_IMU_GYRO, GYRO_SOFTRESET, BMI_SOFTRESET) != BOARD_BUS_OK)
        return HAL_SENSOR_BUS_TIMEOUT;
    board_delay_us(GYRO_RESET_US > ACC_RESET_US ? GYRO_RESET_US : ACC_RESET_US);
    /* after its reset the accelerometer is in I2C mode again: one more rising edge of CSB1 */
    if (bmi_read(BOARD_SPI_IMU, ACC_CHIP_ID, &id, 1) != BOARD_BUS_OK ||
        bmi_read(BOARD_SPI_IMU, ACC_CHIP_ID, &id, 1) != BOARD_BUS_OK)
        return HAL_SENSOR_BUS_TIMEOUT;
    if ((f = imu_id_fault(id, ACC_CHIP_ID_VALUE)) != HAL_SENSOR_OK) return f;

    if (bmi_write(BOARD_SPI_IMU, ACC_PWR_CONF, 0x00u) != BOARD_BUS_OK ||   /* active */
        bmi_write(BOARD_SPI_IMU, ACC_PWR_CTRL, 0x04u) != BOARD_BUS_OK)     /* accelerometer on */
        return HAL_SENSOR_BUS_TIMEOUT;
    board_delay_us(ACC_POWER_US);
    if (bmi_write(BOARD_SPI_IMU, ACC_CONF, 0xACu) != BOARD_BUS_OK ||       /* normal filter, 1600 Hz */
        bmi_write(BOARD_SPI_IMU, ACC_RANGE, 0x01u) != BOARD_BUS_OK ||      /* +-6 g */
        bmi_write(BOARD_SPI_IMU_GYRO, GYRO_RANGE, 0x02u) != BOARD_BUS_OK ||      /* +-500 dps */
        bmi_write(BOARD_SPI_IMU_GYRO, GYRO_BANDWIDTH, 0x02u) != BOARD_BUS_OK)    /* 1 kHz, 116 Hz */
        return HAL_SENSOR_BUS_TIMEOUT;
    return HAL_SENSOR_OK;
}

static int16_t le16(const uint8_t *p) { return (int16_t)(uint16_t)((uint16_t)(p[1] << 8) | p[0]); }

/* The accelerometer's drdy bit holds until its data is read, so it paces the samples; the
 * gyroscope's (GYRO_INT_STAT_1) clears by itself after 280 us and cannot be polled: at 1 kHz its
 * data registers are always fresh at the loop's rate. */
static board_bus_t bmi_sample(bool *ready, int16_t raw[6])
{
    uint8_t status = 0, a[6], g[6];
    board_bus_t r = bmi_read(BOARD_SPI_IMU, ACC_STATUS, &status, 1);
    if (r == BOARD_BUS_OK && status == 0xFFu) r = BOARD_BUS_NACK;   /* bits 6:0 are reserved (0): nobody there */
    *ready = r == BOARD_BUS_OK && (status & ACC_DRDY);
    if (!*ready) return r;
    r = bmi_read(BOARD_SPI_IMU, ACC_X_LSB, a, sizeof a);
    if (r == BOARD_BUS_OK) r = bmi_read(BOARD_SPI_IMU_GYRO, GYRO_RATE_X_LSB, g, sizeof g);
    for (int k = 0; k < 3; k++) {
        raw[k] = le16(&a[2 * k]);
        raw[3 + k] = le16(&g[2 * k]);
    }
    return r;
}

const imu_driver_t imu_bmi088 = {
    .name = "BMI088",
    .init = bmi_init,
    .read = bmi_sample,
    .accel_m_s2_per_count = 6.0f * 9.80665f / 32768.0f,
    .gyro_rad_s_per_count = 3.14159265f / 180.0f / 65.536f,
};
