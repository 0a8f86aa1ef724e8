/* HAL: serial byte streams to the ground station. Port 0 is the telemetry radio (untrusted: anyone
 * nearby can transmit on it); port 1 is the wired link the operator trusts (USB/UART on the bench),
 * the only one over which a keyed blimp accepts SETUP_SIGNING unsigned (DESIGN.md contract 6). */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define HAL_SERIAL_RADIO 0u
#define HAL_SERIAL_WIRED 1u
#define HAL_SERIAL_PORTS 2u

/* Read up to max bytes that have arrived; returns the count (0 when none). Never blocks. */
size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max);
/* Queue len bytes for sending; returns how many were accepted (the rest are dropped). */
size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len);
/* True for a port the operator trusts (the wired link). */
bool hal_serial_is_trusted(uint8_t port);
