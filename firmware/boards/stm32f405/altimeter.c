/* STM32F405 board, hal/altimeter.h: VL53L1X time-of-flight ranger on I2C1 at 400 kHz (RM0090 27.3
 * master mode; ST VL53L1X datasheet DS12385 and UM2510 ultra-lite driver register sequence:
 * model id 0x010F = 0xEACC, boot state 0x00E5, default configuration 0x2D..0x87, data ready in
 * 0x0031, range status 0x0089, range [mm] 0x0096, interrupt clear 0x0086). Every wait is bounded
 * (QEMU's I2C is a stub): a sensor that does not answer is reported absent. */
#include "hal/altimeter.h"

#include "board.h"
#include "hal/clock.h"
#include "modules/hil.h"

#define I2C_WAIT 4000u
#define VL53_MODEL_ID 0x010Fu
#define VL53_BOOT_STATE 0x00E5u
#define VL53_GPIO_STATUS 0x0031u
#define VL53_RANGE_STATUS 0x0089u
#define VL53_RANGE_MM 0x0096u
#define VL53_INT_CLEAR 0x0086u
#define VL53_MODE_START 0x0087u
#define VL53_RAW_STATUS_VALID 9u   /* raw range status "range valid" */

/* The sensor's default configuration for registers 0x2D..0x87 (UM2510 ultra-lite driver), long
 * distance mode, interrupt on new sample; the last byte (0x87 = 0x40) starts ranging. */
static const uint8_t vl53_default_config[91] = {
    0x00, 0x00, 0x00, 0x01, 0x02, 0x00, 0x02, 0x08, 0x00, 0x08, 0x10, 0x01, 0x01, 0x00, 0x00, 0x00,
    0x00, 0xff, 0x00, 0x0F, 0x00, 0x00, 0x00, 0x00, 0x00, 0x20, 0x0b, 0x00, 0x00, 0x02, 0x0a, 0x21,
    0x00, 0x00, 0x05, 0x00, 0x00, 0x00, 0x00, 0xc8, 0x00, 0x00, 0x38, 0xff, 0x01, 0x00, 0x08, 0x00,
    0x00, 0x01, 0xdb, 0x0f, 0x01, 0xf1, 0x0d, 0x01, 0x68, 0x00, 0x80, 0x08, 0xb8, 0x00, 0x00, 0x00,
    0x00, 0x0f, 0x89, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x01, 0x0f, 0x0d, 0x0e, 0x0e, 0x00,
    0x00, 0x02, 0xc7, 0xff, 0x9B, 0x00, 0x00, 0x00, 0x01, 0x01, 0x40,
};

static bool alt_ok;

static bool wait_sr1(uint32_t bit)
{
    for (uint32_t i = 0; i < I2C_WAIT; i++) {
        uint32_t sr1 = I2C1->SR1;
        if (sr1 & I2C_SR1_AF) { I2C1->SR1 = ~I2C_SR1_AF; return false; }   /* NACK */
        if (sr1 & bit) return true;
    }
    return false;
}

static bool i2c_start(uint8_t addr_rw)
{
    I2C1->CR1 |= I2C_CR1_START;
    if (!wait_sr1(I2C_SR1_SB)) return false;
    I2C1->DR = addr_rw;
    return wait_sr1(I2C_SR1_ADDR);
}

static void i2c_stop(void) { I2C1->CR1 |= I2C_CR1_STOP; }

/* START, address + write, the 16-bit register index, then len data bytes; STOP when stop. */
static bool i2c_write_reg(uint16_t reg, const uint8_t *data, uint32_t len, bool stop)
{
    bool ok = i2c_start((uint8_t)(BOARD_VL53_ADDR << 1));
    if (ok) (void)I2C1->SR2;   /* clears ADDR */
    uint8_t idx[2] = {(uint8_t)(reg >> 8), (uint8_t)reg};
    for (uint32_t k = 0; ok && k < 2u + len; k++) {
        I2C1->DR = k < 2u ? idx[k] : data[k - 2u];
        ok = wait_sr1(I2C_SR1_TXE);
    }
    ok = ok && wait_sr1(I2C_SR1_BTF);
    if (stop || !ok) i2c_stop();
    return ok;
}

/* Register index write, repeated START, read 1 or 2 bytes (RM0090 27.3.3 procedures for N = 1, 2). */
static bool i2c_read_reg(uint16_t reg, uint8_t *buf, uint32_t len)
{
    if (!i2c_write_reg(reg, 0, 0, false)) return false;
    bool ok;
    if (len == 1u) {
        I2C1->CR1 &= ~I2C_CR1_ACK;
        ok = i2c_start((uint8_t)((BOARD_VL53_ADDR << 1) | 1u));
        if (ok) (void)I2C1->SR2;
        i2c_stop();
        ok = ok && wait_sr1(I2C_SR1_RXNE);
        if (ok) buf[0] = (uint8_t)I2C1->DR;
    } else {
        I2C1->CR1 |= I2C_CR1_ACK | (1u << 11);   /* POS */
        ok = i2c_start((uint8_t)((BOARD_VL53_ADDR << 1) | 1u));
        if (ok) (void)I2C1->SR2;
        I2C1->CR1 &= ~I2C_CR1_ACK;
        ok = ok && wait_sr1(I2C_SR1_BTF);
        i2c_stop();
        if (ok) { buf[0] = (uint8_t)I2C1->DR; buf[1] = (uint8_t)I2C1->DR; }
        I2C1->CR1 &= ~(1u << 11);
    }
    return ok;
}

static bool vl53_write8(uint16_t reg, uint8_t v) { return i2c_write_reg(reg, &v, 1, true); }

static bool vl53_data_ready(bool *ready)
{
    uint8_t s;
    if (!i2c_read_reg(VL53_GPIO_STATUS, &s, 1)) return false;
    *ready = (s & 1u) != 0;   /* active-high interrupt (0x30 bit 4 = 0 in the configuration) */
    return true;
}

static void delay_ms(uint32_t ms)
{
    uint64_t until = hal_time_us() + 1000u * ms;
    while (hal_time_us() < until) { }
}

void board_altimeter_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOB;
    RCC->APB1ENR |= RCC_APB1_I2C1;
    board_gpio_af(GPIOB, 8, 4);
    board_gpio_af(GPIOB, 9, 4);
    GPIOB->OTYPER |= (1u << 8) | (1u << 9);   /* open drain */
    I2C1->CR1 = I2C_CR1_SWRST;
    I2C1->CR1 = 0;
    I2C1->CR2 = BOARD_APB1_HZ / 1000000u;
    I2C1->CCR = (1u << 15) | (BOARD_APB1_HZ / (3u * 400000u));   /* fast mode, duty 2 */
    I2C1->TRISE = BOARD_APB1_HZ / 1000000u * 300u / 1000u + 1u;
    I2C1->CR1 = I2C_CR1_PE;

    uint8_t id[2] = {0};
    alt_ok = i2c_read_reg(VL53_MODEL_ID, id, 2) && id[0] == 0xEAu && id[1] == 0xCCu;
    if (!alt_ok) return;   /* absent (as in QEMU) */
    uint8_t booted = 0;
    for (int i = 0; i < 100 && !(booted & 1u); i++) {
        if (!i2c_read_reg(VL53_BOOT_STATE, &booted, 1)) booted = 0;
        delay_ms(1);
    }
    alt_ok = (booted & 1u) && i2c_write_reg(0x2Du, vl53_default_config, sizeof vl53_default_config, true);
    /* the first measurement calibrates the VHV; then stop, fix the VHV loop bound, start again */
    bool ready = false;
    for (int i = 0; alt_ok && i < 200 && !ready; i++) {
        alt_ok = vl53_data_ready(&ready);
        delay_ms(1);
    }
    alt_ok = alt_ok && ready && vl53_write8(VL53_INT_CLEAR, 1) && vl53_write8(VL53_MODE_START, 0) &&
             vl53_write8(0x0008u, 0x09u) && vl53_write8(0x000Bu, 0x00u) && vl53_write8(VL53_MODE_START, 0x40u);
}

bool hal_altimeter_read(hal_altimeter_sample_t *out)
{
    if (hil_active()) return hil_altimeter_read(out);
    if (!alt_ok) return false;
    bool ready = false;
    if (!vl53_data_ready(&ready) || !ready) return false;
    uint8_t status = 0, mm[2] = {0};
    bool ok = i2c_read_reg(VL53_RANGE_STATUS, &status, 1) && i2c_read_reg(VL53_RANGE_MM, mm, 2);
    (void)vl53_write8(VL53_INT_CLEAR, 1);
    out->range_m = (float)((uint16_t)(mm[0] << 8) | mm[1]) * 0.001f;
    out->valid = ok && (status & 0x1Fu) == VL53_RAW_STATUS_VALID;
    out->time_us = hal_time_us();
    return true;
}
