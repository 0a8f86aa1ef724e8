/* STM32F405 board, hal/clock.h: 168 MHz from the 8 MHz HSE through the main PLL (RM0090 6.3.2,
 * 6.3.3), 5 flash wait states (RM0090 3.5.1, 2.7-3.6 V), and time from SysTick at 1 kHz on the
 * core clock (ARMv7-M ARM B3.3) plus the counter's sub-millisecond part. Every ready-bit wait is
 * bounded: QEMU's RCC is a stub, and a dead crystal must not stop the board (it stays on HSI). */
#include "hal/clock.h"

#include "board.h"

static volatile uint64_t systick_ms;
static uint32_t systick_reload;

void SysTick_Handler(void);
void SysTick_Handler(void) { systick_ms++; }

static bool wait_set(volatile uint32_t *reg, uint32_t bit)
{
    for (uint32_t i = 0; i < BOARD_CLOCK_WAIT; i++) {
        if (*reg & bit) return true;
    }
    return false;
}

void board_clock_init(void)
{
    RCC->APB1ENR |= RCC_APB1_PWR;
    RCC->CR |= RCC_CR_HSEON;
    bool hse = wait_set(&RCC->CR, RCC_CR_HSERDY);
    /* PLL: VCO in = 8 MHz / M(8) = 1 MHz, VCO = x N(336), SYSCLK = / P(2), USB = / Q(7) */
    uint32_t src = hse ? (1u << 22) : 0u;   /* PLLSRC: HSE, else HSI 16 MHz with M 16 */
    uint32_t m = hse ? 8u : 16u;
    RCC->PLLCFGR = (1u << 29) | m | (336u << 6) | (0u << 16) | src | (7u << 24);   /* bit 29: reserved, reset value 1 */
    RCC->CR |= RCC_CR_PLLON;
    (void)wait_set(&RCC->CR, RCC_CR_PLLRDY);
    FLASH->ACR = 5u | (1u << 8) | (1u << 9) | (1u << 10);   /* 5 WS, prefetch, I- and D-cache */
    /* AHB /1, APB1 /4 (42 MHz), APB2 /2 (84 MHz), then SYSCLK = PLL */
    RCC->CFGR = (RCC->CFGR & ~0xFCF3u) | (5u << 10) | (4u << 13) | 2u;
    for (uint32_t i = 0; i < BOARD_CLOCK_WAIT && ((RCC->CFGR >> 2) & 3u) != 2u; i++) { }

    systick_reload = BOARD_SYSCLK_HZ / 1000u - 1u;
    SYST_RVR = systick_reload;
    SYST_CVR = 0;
    SYST_CSR = 7u;   /* enable, interrupt, core clock */
}

/* The millisecond count and the SysTick value of one instant (read again if a tick came between). */
static uint64_t systick_snapshot(uint32_t *val)
{
    uint64_t ms1, ms2;
    do {
        ms1 = systick_ms;
        *val = SYST_CVR;
        ms2 = systick_ms;
    } while (ms1 != ms2);
    return ms1;
}

uint32_t board_cycles(void)
{
    uint32_t val;
    uint64_t ms = systick_snapshot(&val);
    return (uint32_t)ms * (systick_reload + 1u) + (systick_reload - val);
}

uint64_t hal_time_us(void)
{
    uint32_t val;
    uint64_t ms = systick_snapshot(&val);
    return ms * 1000u + (uint64_t)((systick_reload - val) / (BOARD_SYSCLK_HZ / 1000000u));
}

void board_delay_us(uint32_t us)
{
    uint64_t until = hal_time_us() + us;
    while (hal_time_us() < until) { }
}
