/* The hostbus board's I2C1 (stm32f405/board.h board_i2c_*): register accesses handed to the
 * VL53L1X model at 0x29. An address nobody answers is NACKed, as is a silent device
 * (HOSTBUS_FAULT_SILENT); HOSTBUS_FAULT_TIMEOUT is a bus held low (the STM32's bounded flag wait
 * runs out). Reads keep the STM32 driver's limit of 1 or 2 bytes. */
#include "../stm32f405/board.h"
#include "models.h"

#define VL53_ADDR 0x29u

static struct {
    hostbus_fault_t fault;
    bool present;
    uint32_t transfers;
} bus;

void hostbus_i2c_reset(void) { bus.fault = HOSTBUS_FAULT_NONE; bus.transfers = 0; }
void hostbus_i2c_fault(hostbus_fault_t f) { bus.fault = f; }
uint32_t hostbus_i2c_transfers(void) { return bus.transfers; }
void board_i2c_init(void) { }

static board_bus_t check(uint8_t addr7)
{
    bus.transfers++;
    if (bus.fault == HOSTBUS_FAULT_TIMEOUT) return BOARD_BUS_TIMEOUT;
    if (addr7 != VL53_ADDR || bus.fault == HOSTBUS_FAULT_SILENT || !hostbus_vl53_powered()) return BOARD_BUS_NACK;
    return BOARD_BUS_OK;
}

board_bus_t board_i2c_write(uint8_t addr7, uint16_t reg, const uint8_t *data, uint32_t len)
{
    board_bus_t r = check(addr7);
    if (r == BOARD_BUS_OK) vl53l1x_model_write(reg, data, len);
    return r;
}

board_bus_t board_i2c_read(uint8_t addr7, uint16_t reg, uint8_t *buf, uint32_t len)
{
    if (len != 1u && len != 2u) return BOARD_BUS_TIMEOUT;
    board_bus_t r = check(addr7);
    if (r == BOARD_BUS_OK) vl53l1x_model_read(reg, buf, len);
    return r;
}
