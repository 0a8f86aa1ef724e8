/* CRC-16/MCRF4XX (poly 0x1021 reflected, the "X.25" CRC of MAVLink, checksum.h), one table look-up
 * per byte instead of checksum.h's shifts (the classic byte-wise table method, Sarwate 1988). The
 * link plugs it into the generated library through its HAVE_CRC_ACCUMULATE hook. */
#pragma once
#include <stdint.h>

extern const uint16_t crc16_mcrf4xx_table[256];

static inline uint16_t crc16_mcrf4xx_step(uint16_t crc, uint8_t byte)
{
    return (uint16_t)((crc >> 8) ^ crc16_mcrf4xx_table[(uint8_t)(crc ^ byte)]);
}
