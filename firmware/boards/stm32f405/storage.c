/* STM32F405 board, hal/storage.h: both slots live together in one record, kept in flash sectors 1
 * and 2 used in turn (RM0090 3.6: sector erase, 32-bit programming; the flash API of board.h, in
 * flash.c). A save writes the whole record into the sector not holding the newest one: data, then
 * header with sequence number and CRC-32, then the commit word last. Load takes the valid record
 * (commit word, CRC) with the highest sequence number, so a power cut at any point of a save
 * leaves the previous record in force (tests/board/test_storage_powercut.py cuts at every byte). */
#include "hal/storage.h"

#include <string.h>

#include "board.h"

#define STORAGE_COMMIT 0x52545342u           /* "BSTR" */

typedef struct {
    uint32_t seq;
    uint16_t len[HAL_STORAGE_SLOTS];
    uint32_t crc;      /* CRC-32 over seq, len[] and each slot's len bytes */
    uint32_t commit;   /* STORAGE_COMMIT, programmed last */
} record_header_t;

#define DATA_OFFSET 16u
_Static_assert(sizeof(record_header_t) == DATA_OFFSET, "record header is 16 bytes");
_Static_assert(DATA_OFFSET + HAL_STORAGE_SLOTS * HAL_STORAGE_SLOT_SIZE <= BOARD_STORAGE_SECTOR_BYTES,
               "a record fits one sector");

static const record_header_t *header_at(int s) { return (const record_header_t *)(const void *)board_flash_storage(s); }
static const uint8_t *slot_data(int s, int slot)
{
    return board_flash_storage(s) + DATA_OFFSET + (uint32_t)slot * HAL_STORAGE_SLOT_SIZE;
}

static uint32_t crc32_update(uint32_t crc, const uint8_t *p, size_t n)
{
    crc = ~crc;
    while (n--) {
        crc ^= *p++;
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static uint32_t record_crc(uint32_t seq, const uint16_t len[HAL_STORAGE_SLOTS], const uint8_t *const data[HAL_STORAGE_SLOTS])
{
    uint32_t crc = crc32_update(0, (const uint8_t *)&seq, 4);
    crc = crc32_update(crc, (const uint8_t *)len, 2u * HAL_STORAGE_SLOTS);
    for (int k = 0; k < HAL_STORAGE_SLOTS; k++) crc = crc32_update(crc, data[k], len[k]);
    return crc;
}

static bool record_valid(int s)
{
    const record_header_t *h = header_at(s);
    if (h->commit != STORAGE_COMMIT) return false;
    for (int k = 0; k < HAL_STORAGE_SLOTS; k++) if (h->len[k] > HAL_STORAGE_SLOT_SIZE) return false;
    const uint8_t *data[HAL_STORAGE_SLOTS];
    for (int k = 0; k < HAL_STORAGE_SLOTS; k++) data[k] = slot_data(s, k);
    return record_crc(h->seq, h->len, data) == h->crc;
}

/* Index of the sector with the newest valid record, or -1. */
static int newest(void)
{
    bool a = record_valid(0), b = record_valid(1);
    if (a && b) return (int32_t)(header_at(1)->seq - header_at(0)->seq) > 0 ? 1 : 0;
    return a ? 0 : (b ? 1 : -1);
}

bool hal_storage_load(hal_storage_slot_t slot, void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS) return false;
    int s = newest();
    if (s < 0 || header_at(s)->len[slot] == 0) return false;
    size_t stored = header_at(s)->len[slot];
    memset(buf, 0, len);
    memcpy(buf, slot_data(s, (int)slot), len < stored ? len : stored);
    return true;
}

bool hal_storage_save(hal_storage_slot_t slot, const void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || len > HAL_STORAGE_SLOT_SIZE) return false;
    int cur = newest();
    int dst = cur == 0 ? 1 : 0;
    record_header_t h = {.seq = cur < 0 ? 1u : header_at(cur)->seq + 1u, .commit = STORAGE_COMMIT};
    const uint8_t *data[HAL_STORAGE_SLOTS];
    for (int k = 0; k < HAL_STORAGE_SLOTS; k++) {
        if (k == (int)slot) { data[k] = buf; h.len[k] = (uint16_t)len; }
        else if (cur >= 0) { data[k] = slot_data(cur, k); h.len[k] = header_at(cur)->len[k]; }
        else { data[k] = (const uint8_t *)""; h.len[k] = 0; }
    }
    h.crc = record_crc(h.seq, h.len, data);

    board_flash_begin();
    bool ok = board_flash_erase_storage(dst);
    for (int k = 0; ok && k < HAL_STORAGE_SLOTS; k++) {
        ok = board_flash_program_storage(dst, DATA_OFFSET + (uint32_t)k * HAL_STORAGE_SLOT_SIZE, data[k], h.len[k]);
    }
    ok = ok && board_flash_program_storage(dst, 0, (const uint8_t *)&h, DATA_OFFSET - 4u);   /* all but commit */
    ok = ok && board_flash_program_storage(dst, DATA_OFFSET - 4u, (const uint8_t *)&h.commit, 4u);
    board_flash_end();
    /* read back: the new record must be the newest valid one and hold exactly what was asked */
    return ok && newest() == dst && memcmp(slot_data(dst, (int)slot), buf, len) == 0;
}
