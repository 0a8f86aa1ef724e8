/* SITL board, hal/serial.h: byte FIFOs per port; the simulator moves them through the radio model
 * (port 0) or straight through (port 1, the trusted wired link). */
#include "hal/serial.h"

#include "sitl_state.h"

size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? sitl_fifo_pop(&sitl.rx[port], buf, max) : 0;
}

size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? sitl_fifo_push(&sitl.tx[port], buf, len) : 0;
}

bool hal_serial_is_trusted(uint8_t port) { return port == HAL_SERIAL_WIRED; }
