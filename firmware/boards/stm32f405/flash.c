/* STM32F405 board: erase and program of the two storage sectors (RM0090 3.6.2 - 3.6.4: unlock by
 * KEYR, sector erase by SER/SNB/STRT, 32-bit programming with PSIZE x32, BSY polled with a bounded
 * wait that kicks the watchdog; RM0090 3.5.4: the data cache reset after writing). storage.c keeps
 * the records on top of these; firmware/boards/hostbus/flash.c is the same API over a host model. */
#include <string.h>

#include "board.h"
#include "hal/clock.h"

#define FLASH_ERASE_TIMEOUT_US 2000000u   /* RM0090 / DS8626: 16 KiB sector erase, max 500 ms */
#define FLASH_WRITE_TIMEOUT_US 1000u

static const uint32_t sector_addr[2] = {BOARD_STORAGE_A, BOARD_STORAGE_B};
static const uint32_t sector_num[2] = {BOARD_STORAGE_SECTOR_A, BOARD_STORAGE_SECTOR_B};

const uint8_t *board_flash_storage(int s) { return (const uint8_t *)sector_addr[s]; }

static bool flash_wait(uint32_t timeout_us)
{
    uint64_t start = hal_time_us();
    while (FLASH->SR & FLASH_SR_BSY) {
        board_watchdog_kick();
        if (hal_time_us() - start > timeout_us) return false;
    }
    return (FLASH->SR & FLASH_SR_ERRORS) == 0;
}

void board_flash_begin(void)
{
    if (FLASH->CR & FLASH_CR_LOCK) {
        FLASH->KEYR = FLASH_KEY1;
        FLASH->KEYR = FLASH_KEY2;
    }
    FLASH->SR = FLASH_SR_ERRORS | 1u;   /* clear stale error flags and EOP */
}

bool board_flash_erase_storage(int s)
{
    if (!flash_wait(FLASH_WRITE_TIMEOUT_US)) return false;
    FLASH->CR = FLASH_CR_PSIZE_X32 | FLASH_CR_SER | (sector_num[s] << FLASH_CR_SNB_SHIFT);
    FLASH->CR |= FLASH_CR_STRT;
    bool ok = flash_wait(FLASH_ERASE_TIMEOUT_US);
    FLASH->CR = 0;
    return ok;
}

bool board_flash_program_storage(int s, uint32_t offset, const uint8_t *src, uint32_t n)
{
    uint32_t addr = sector_addr[s] + offset;
    FLASH->CR = FLASH_CR_PSIZE_X32 | FLASH_CR_PG;
    bool ok = true;
    for (uint32_t off = 0; ok && off < n; off += 4) {
        uint32_t word = 0xFFFFFFFFu;
        memcpy(&word, src + off, n - off < 4 ? n - off : 4);
        *(volatile uint32_t *)(addr + off) = word;
        ok = flash_wait(FLASH_WRITE_TIMEOUT_US);
    }
    FLASH->CR = 0;
    return ok;
}

void board_flash_end(void)
{
    FLASH->CR = FLASH_CR_LOCK;
    /* the data cache may still hold the old contents: reset it with DCEN off, then restore */
    uint32_t acr = FLASH->ACR;
    FLASH->ACR = acr & ~(1u << 10);                  /* DCEN off */
    FLASH->ACR = (acr & ~(1u << 10)) | (1u << 12);   /* DCRST */
    FLASH->ACR = acr & ~(1u << 12);                  /* DCEN back as it was */
}
