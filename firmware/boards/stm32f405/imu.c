/* STM32F405 board, hal/imu.h: ICM-42688-P on SPI1, mode 3, 10.5 MHz (TDK DS-000347 rev 1.x:
 * 14.1 SPI, 15 register map bank 0: WHO_AM_I 0x75 = 0x47, PWR_MGMT0 0x4E, GYRO_CONFIG0 0x4F,
 * ACCEL_CONFIG0 0x50, INT_STATUS 0x2D, ACCEL_DATA_X1 0x1F.., big-endian). +-500 dps, +-4 g, 1 kHz.
 * Mounting: chip x forward, y left, z up, so body FRD = (x, -y, -z). In HIL mode (modules/hil.h)
 * the samples come from HIL_SENSOR instead. */
#include "hal/imu.h"

#include "board.h"
#include "hal/clock.h"
#include "modules/hil.h"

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
#define ICM_GYRO_RAD_S_PER_LSB (3.14159265f / 180.0f / 65.5f)
#define ICM_ACCEL_M_S2_PER_LSB (9.80665f / 8192.0f)
#define SPI_WAIT 2000u

static bool imu_ok;

static void cs(bool select) { GPIOA->BSRR = select ? (1u << (BOARD_SPI_CS_PIN + 16u)) : (1u << BOARD_SPI_CS_PIN); }

static bool spi_xfer(uint8_t out, uint8_t *in)
{
    uint32_t i = 0;
    while (!(SPI1->SR & SPI_SR_TXE)) if (++i > SPI_WAIT) return false;
    SPI1->DR = out;
    i = 0;
    while (!(SPI1->SR & SPI_SR_RXNE)) if (++i > SPI_WAIT) return false;
    *in = (uint8_t)SPI1->DR;
    return true;
}

static bool icm_read(uint8_t reg, uint8_t *buf, uint32_t len)
{
    uint8_t dummy;
    cs(true);
    bool ok = spi_xfer(reg | ICM_READ, &dummy);
    for (uint32_t k = 0; ok && k < len; k++) ok = spi_xfer(0, &buf[k]);
    cs(false);
    return ok;
}

static bool icm_write(uint8_t reg, uint8_t value)
{
    uint8_t dummy;
    cs(true);
    bool ok = spi_xfer(reg, &dummy) && spi_xfer(value, &dummy);
    cs(false);
    return ok;
}

static void delay_cycles(uint32_t n) { for (volatile uint32_t i = 0; i < n; i++) { } }

void board_imu_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOA;
    RCC->APB2ENR |= RCC_APB2_SPI1;
    board_gpio_af(GPIOA, 5, 5);
    board_gpio_af(GPIOA, 6, 5);
    board_gpio_af(GPIOA, 7, 5);
    board_gpio_output(GPIOA, BOARD_SPI_CS_PIN);
    cs(false);
    /* master, CPOL 1, CPHA 1, f_PCLK2 / 8 = 10.5 MHz, software NSS */
    SPI1->CR1 = (1u << 0) | (1u << 1) | (1u << 2) | (2u << 3) | (1u << 8) | (1u << 9);
    SPI1->CR1 |= 1u << 6;   /* SPE */
    uint8_t who = 0;
    imu_ok = icm_write(ICM_DEVICE_CONFIG, 0x01u);   /* soft reset; 1 ms before the next write */
    delay_cycles(BOARD_SYSCLK_HZ / 4000u);
    imu_ok = imu_ok && icm_read(ICM_WHO_AM_I, &who, 1) && who == ICM_WHO_AM_I_VALUE;
    if (!imu_ok) return;   /* absent (as in QEMU): hal_imu_read says so; HIL may take over */
    imu_ok = icm_write(ICM_GYRO_CONFIG0, (2u << 5) | 6u) &&    /* +-500 dps, 1 kHz */
             icm_write(ICM_ACCEL_CONFIG0, (2u << 5) | 6u) &&   /* +-4 g, 1 kHz */
             icm_write(ICM_PWR_MGMT0, 0x0Fu);                  /* gyro and accel low-noise mode */
}

static float be16(const uint8_t *p) { return (float)(int16_t)((uint16_t)(p[0] << 8) | p[1]); }

bool hal_imu_read(hal_imu_sample_t *out)
{
    if (hil_active()) return hil_imu_read(out);
    if (!imu_ok) return false;
    uint8_t status = 0, d[12];
    if (!icm_read(ICM_INT_STATUS, &status, 1) || !(status & ICM_DATA_RDY)) return false;
    if (!icm_read(ICM_ACCEL_DATA_X1, d, sizeof d)) return false;
    out->accel_m_s2[0] = be16(&d[0]) * ICM_ACCEL_M_S2_PER_LSB;
    out->accel_m_s2[1] = -be16(&d[2]) * ICM_ACCEL_M_S2_PER_LSB;
    out->accel_m_s2[2] = -be16(&d[4]) * ICM_ACCEL_M_S2_PER_LSB;
    out->gyro_rad_s[0] = be16(&d[6]) * ICM_GYRO_RAD_S_PER_LSB;
    out->gyro_rad_s[1] = -be16(&d[8]) * ICM_GYRO_RAD_S_PER_LSB;
    out->gyro_rad_s[2] = -be16(&d[10]) * ICM_GYRO_RAD_S_PER_LSB;
    out->time_us = hal_time_us();
    return true;
}
