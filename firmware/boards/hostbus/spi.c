/* The hostbus board's SPI1 (stm32f405/board.h board_spi_*): one transaction per chip select,
 * handed to the model of the chip on that select (ICM-42688-P or the BMI088's accelerometer on
 * the IMU select, the BMI088's gyroscope on the second). A select with nobody on it reads 0x00
 * (MISO pulled down). HOSTBUS_FAULT_TIMEOUT ends the transfer as the STM32's bounded wait would. */
#include <string.h>

#include "../stm32f405/board.h"
#include "models.h"

static struct {
    hostbus_fault_t fault[HOSTBUS_DEVS];
    uint32_t transfers[HOSTBUS_DEVS];
} bus;

void hostbus_spi_reset(void) { memset(&bus, 0, sizeof bus); }
void board_spi_init(void) { }

void hostbus_bus_fault(hostbus_dev_t d, hostbus_fault_t f, uint32_t a)
{
    (void)a;
    if (d < HOSTBUS_DEVS) bus.fault[d] = f;
    if (d == HOSTBUS_DEV_ALT) hostbus_i2c_fault(f);
}

uint32_t hostbus_bus_transfers(hostbus_dev_t dev)
{
    return dev == HOSTBUS_DEV_ALT ? hostbus_i2c_transfers() : (dev < HOSTBUS_DEVS ? bus.transfers[dev] : 0u);
}

board_bus_t board_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint32_t n)
{
    hostbus_dev_t d = dev == BOARD_SPI_IMU_GYRO ? HOSTBUS_DEV_IMU_GYRO : HOSTBUS_DEV_IMU;
    bus.transfers[d]++;
    uint8_t out[64] = {0}, in[64] = {0};
    if (n > sizeof out) return BOARD_BUS_TIMEOUT;
    if (tx) memcpy(out, tx, n);
    if (bus.fault[d] == HOSTBUS_FAULT_TIMEOUT) return BOARD_BUS_TIMEOUT;
    uint8_t icm[64], acc[64];
    if (d == HOSTBUS_DEV_IMU) {
        /* both chips see the select; only the one fitted answers (the other's model is unpowered) */
        icm42688_model_xfer(out, icm, n);
        bmi088_model_xfer(false, out, acc, n);
        for (uint32_t k = 0; k < n; k++) in[k] = (uint8_t)(icm[k] | acc[k]);
    } else {
        bmi088_model_xfer(true, out, in, n);
    }
    if (rx) memcpy(rx, in, n);
    return BOARD_BUS_OK;
}
