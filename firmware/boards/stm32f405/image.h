/* The image header: 64 bytes at BOARD_IMAGE_HEADER_OFFSET in the flashed image, read by the flasher
 * (tools/flash/image.py, which also writes image_size and image_crc after the link) and by the
 * ground station. Little-endian; the layout is part of the contract with tools/flash/image.py. */
#pragma once
#include <stdint.h>

#define IMAGE_MAGIC 0x504D4C42u     /* "BLMP" */
#define IMAGE_HEADER_VERSION 1u

typedef struct {
    uint32_t magic;             /* IMAGE_MAGIC */
    uint16_t header_version;    /* IMAGE_HEADER_VERSION */
    uint16_t board_id;          /* BOARD_ID */
    uint32_t chip_id;           /* AN3155 Get ID / DBGMCU DEV_ID the image is built for */
    uint32_t fw_version;        /* MAVLink flight_sw_version: major<<24 | minor<<16 | patch<<8 | type */
    uint32_t dialect_crc;       /* first 8 hex digits of sha256(mavlink_dialect/blimp.xml) */
    uint32_t load_address;      /* where byte 0 of the .bin goes (flash base) */
    uint32_t image_size;        /* [bytes] of the .bin (patched after the link) */
    uint32_t image_crc;         /* CRC-32 (IEEE, as zlib) of the .bin with this field zeroed */
    uint32_t keep_start;        /* [address] first byte a flasher must not erase (storage) */
    uint32_t keep_end;          /* [address] one past the last */
    uint32_t flags;             /* reserved, 0 */
    uint8_t reserved[20];
} image_header_t;

_Static_assert(sizeof(image_header_t) == 64, "image header is 64 bytes");

extern const image_header_t image_header;
