/* STM32F405 board: SPI1 master, mode 3, f_PCLK2 / 8 = 10.5 MHz, software chip selects (RM0090 28.3.3
 * full-duplex master; the ICM-42688-P and BMI088 both take mode 3 up to 10 MHz). Every flag wait is
 * bounded: a peripheral that never raises TXE/RXNE ends the transfer as BOARD_BUS_TIMEOUT. */
#include "board.h"

#define SPI_WAIT 2000u

static void cs(uint8_t dev, bool select)
{
    gpio_t *port = dev == BOARD_SPI_IMU_GYRO ? GPIOC : GPIOA;
    uint32_t pin = dev == BOARD_SPI_IMU_GYRO ? BOARD_SPI_CS2_PIN : BOARD_SPI_CS_PIN;
    port->BSRR = select ? (1u << (pin + 16u)) : (1u << pin);
}

void board_spi_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOA | RCC_AHB1_GPIOC;
    RCC->APB2ENR |= RCC_APB2_SPI1;
    board_gpio_af(GPIOA, 5, 5);
    board_gpio_af(GPIOA, 6, 5);
    board_gpio_af(GPIOA, 7, 5);
    board_gpio_output(GPIOA, BOARD_SPI_CS_PIN);
    board_gpio_output(GPIOC, BOARD_SPI_CS2_PIN);
    cs(BOARD_SPI_IMU, false);
    cs(BOARD_SPI_IMU_GYRO, false);
    /* master, CPOL 1, CPHA 1, f_PCLK2 / 8 = 10.5 MHz, software NSS */
    SPI1->CR1 = (1u << 0) | (1u << 1) | (1u << 2) | (2u << 3) | (1u << 8) | (1u << 9);
    SPI1->CR1 |= 1u << 6;   /* SPE */
}

static bool xfer_byte(uint8_t out, uint8_t *in)
{
    uint32_t i = 0;
    while (!(SPI1->SR & SPI_SR_TXE)) if (++i > SPI_WAIT) return false;
    SPI1->DR = out;
    i = 0;
    while (!(SPI1->SR & SPI_SR_RXNE)) if (++i > SPI_WAIT) return false;
    *in = (uint8_t)SPI1->DR;
    return true;
}

board_bus_t board_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint32_t n)
{
    cs(dev, true);
    bool ok = true;
    for (uint32_t k = 0; ok && k < n; k++) {
        uint8_t in = 0;
        ok = xfer_byte(tx ? tx[k] : 0u, &in);
        if (rx) rx[k] = in;
    }
    cs(dev, false);
    return ok ? BOARD_BUS_OK : BOARD_BUS_TIMEOUT;
}
