/* Model of the STM32F405's flash for the two storage sectors (stm32f405/board.h board_flash_*;
 * RM0090 3.6): a sector erase sets every byte to 0xFF, programming can only clear bits (the
 * stored byte becomes old & new), words are programmed at 4-byte-aligned offsets. Power can fail
 * after any flash event: each byte programmed is one event (a word can stop half-written), and an
 * erase is HOSTBUS_FLASH_ERASE_STEPS events, each clearing 4 of the sector's 4096 words in a
 * scattered order (word i * 1237 mod 4096): an erase cut short leaves any mix of erased and old
 * words, the record header's words (sequence number, lengths, CRC, commit) erased one at a time.
 * After the cut nothing changes any more and every call fails. */
#include <string.h>

#include "../stm32f405/board.h"
#include "models.h"

#define SECTOR HOSTBUS_FLASH_SECTOR_BYTES

static struct {
    _Alignas(4) uint8_t mem[2][SECTOR];
    int64_t budget;    /* events left before the cut; negative: no cut */
    bool cut;
    uint64_t events;
} f;

void hostbus_flash_reset(void)
{
    memset(f.mem, 0xFF, sizeof f.mem);
    f.budget = -1;
    f.cut = false;
    f.events = 0;
}

void hostbus_flash_load(int s, const uint8_t *data) { if (s == 0 || s == 1) memcpy(f.mem[s], data, SECTOR); }
void hostbus_flash_read(int s, uint8_t *out) { if (s == 0 || s == 1) memcpy(out, f.mem[s], SECTOR); }
void hostbus_flash_cut_after(int64_t events) { f.budget = events; f.cut = false; }
bool hostbus_flash_cut(void) { return f.cut; }
uint64_t hostbus_flash_events(void) { return f.events; }

/* One event; false once the power is gone. */
static bool event(void)
{
    if (f.cut) return false;
    if (f.budget == 0) { f.cut = true; return false; }
    if (f.budget > 0) f.budget--;
    f.events++;
    return true;
}

const uint8_t *board_flash_storage(int s) { return f.mem[s == 1 ? 1 : 0]; }
void board_flash_begin(void) { }
void board_flash_end(void) { }

bool board_flash_erase_storage(int s)
{
    if (s != 0 && s != 1) return false;
    const uint32_t words = SECTOR / 4u, per_step = words / HOSTBUS_FLASH_ERASE_STEPS;
    for (uint32_t k = 0; k < HOSTBUS_FLASH_ERASE_STEPS; k++) {
        if (!event()) return false;
        for (uint32_t j = 0; j < per_step; j++) {
            uint32_t w = ((k * per_step + j) * 1237u) % words;   /* 1237 is odd: a permutation */
            memset(f.mem[s] + 4u * w, 0xFF, 4);
        }
    }
    return true;
}

bool board_flash_program_storage(int s, uint32_t offset, const uint8_t *src, uint32_t n)
{
    if ((s != 0 && s != 1) || offset % 4u != 0 || offset + ((n + 3u) & ~3u) > SECTOR) return false;
    for (uint32_t k = 0; k < ((n + 3u) & ~3u); k++) {   /* whole words, padded with 0xFF, as flash.c */
        if (!event()) return false;
        f.mem[s][offset + k] &= k < n ? src[k] : 0xFFu;
    }
    return !f.cut;
}
