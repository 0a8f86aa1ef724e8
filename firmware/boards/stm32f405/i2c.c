/* STM32F405 board: I2C1 master at 400 kHz (RM0090 27.3.3 master transmitter / receiver, the
 * procedures for 1 and 2 received bytes) with 16-bit register indexes, as the VL53L1X takes them.
 * Every flag wait is bounded (QEMU's I2C is a stub; a slave holding SCL low must not stop the
 * board): a NACK (AF) ends the transfer as BOARD_BUS_NACK, a flag that never comes as
 * BOARD_BUS_TIMEOUT; both send STOP. */
#include "board.h"

#define I2C_WAIT 4000u

void board_i2c_init(void)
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
}

static board_bus_t wait_sr1(uint32_t bit)
{
    for (uint32_t i = 0; i < I2C_WAIT; i++) {
        uint32_t sr1 = I2C1->SR1;
        if (sr1 & I2C_SR1_AF) { I2C1->SR1 = ~I2C_SR1_AF; return BOARD_BUS_NACK; }
        if (sr1 & bit) return BOARD_BUS_OK;
    }
    return BOARD_BUS_TIMEOUT;
}

static board_bus_t start(uint8_t addr_rw)
{
    I2C1->CR1 |= I2C_CR1_START;
    board_bus_t r = wait_sr1(I2C_SR1_SB);
    if (r != BOARD_BUS_OK) return r;
    I2C1->DR = addr_rw;
    return wait_sr1(I2C_SR1_ADDR);
}

static void stop(void) { I2C1->CR1 |= I2C_CR1_STOP; }

/* START, address + write, the register index, len data bytes; STOP when stop or on failure. */
static board_bus_t write_reg(uint8_t addr7, uint16_t reg, const uint8_t *data, uint32_t len, bool end)
{
    board_bus_t r = start((uint8_t)(addr7 << 1));
    if (r == BOARD_BUS_OK) (void)I2C1->SR2;   /* clears ADDR */
    uint8_t idx[2] = {(uint8_t)(reg >> 8), (uint8_t)reg};
    for (uint32_t k = 0; r == BOARD_BUS_OK && k < 2u + len; k++) {
        I2C1->DR = k < 2u ? idx[k] : data[k - 2u];
        r = wait_sr1(I2C_SR1_TXE);
    }
    if (r == BOARD_BUS_OK) r = wait_sr1(I2C_SR1_BTF);
    if (end || r != BOARD_BUS_OK) stop();
    return r;
}

board_bus_t board_i2c_write(uint8_t addr7, uint16_t reg, const uint8_t *data, uint32_t len)
{
    return write_reg(addr7, reg, data, len, true);
}

board_bus_t board_i2c_read(uint8_t addr7, uint16_t reg, uint8_t *buf, uint32_t len)
{
    if (len != 1u && len != 2u) return BOARD_BUS_TIMEOUT;
    board_bus_t r = write_reg(addr7, reg, 0, 0, false);
    if (r != BOARD_BUS_OK) return r;
    uint8_t rd = (uint8_t)((addr7 << 1) | 1u);
    if (len == 1u) {
        I2C1->CR1 &= ~I2C_CR1_ACK;
        r = start(rd);
        if (r == BOARD_BUS_OK) (void)I2C1->SR2;
        stop();
        if (r == BOARD_BUS_OK) r = wait_sr1(I2C_SR1_RXNE);
        if (r == BOARD_BUS_OK) buf[0] = (uint8_t)I2C1->DR;
    } else {
        I2C1->CR1 |= I2C_CR1_ACK | (1u << 11);   /* POS */
        r = start(rd);
        if (r == BOARD_BUS_OK) (void)I2C1->SR2;
        I2C1->CR1 &= ~I2C_CR1_ACK;
        if (r == BOARD_BUS_OK) r = wait_sr1(I2C_SR1_BTF);
        stop();
        if (r == BOARD_BUS_OK) { buf[0] = (uint8_t)I2C1->DR; buf[1] = (uint8_t)I2C1->DR; }
        I2C1->CR1 &= ~(1u << 11);
    }
    return r;
}
