/* STM32F405 board, hal/system.h: reboot by SYSRESETREQ (ARMv7-M ARM B3.2.6 AIRCR), the independent
 * watchdog (RM0090 19: LSI ~32 kHz / 32, reload for BOARD_IWDG_TIMEOUT_MS) and the GPIO set-up
 * helpers the other board files share (RM0090 8.4). */
#include "hal/system.h"

#include "board.h"

void board_gpio_af(gpio_t *port, uint32_t pin, uint32_t af)
{
    port->MODER = (port->MODER & ~(3u << (2u * pin))) | (2u << (2u * pin));
    port->OSPEEDR |= 2u << (2u * pin);   /* fast */
    volatile uint32_t *afr = &port->AFR[pin >> 3];
    uint32_t shift = 4u * (pin & 7u);
    *afr = (*afr & ~(0xFu << shift)) | (af << shift);
}

void board_gpio_output(gpio_t *port, uint32_t pin)
{
    port->MODER = (port->MODER & ~(3u << (2u * pin))) | (1u << (2u * pin));
}

void board_watchdog_start(void)
{
    IWDG_KR = 0xCCCCu;          /* start (also starts the LSI) */
    IWDG_KR = 0x5555u;          /* unlock PR/RLR */
    IWDG_PR = 3u;               /* / 32: 1 ms per count at 32 kHz */
    IWDG_RLR = BOARD_IWDG_TIMEOUT_MS;
    IWDG_KR = 0xAAAAu;          /* reload */
}

void board_watchdog_kick(void) { IWDG_KR = 0xAAAAu; }

void hal_system_reboot(void)
{
    __asm volatile("dsb" ::: "memory");
    SCB_AIRCR = 0x05FA0004u;    /* VECTKEY | SYSRESETREQ */
    __asm volatile("dsb" ::: "memory");
    for (;;) { }
}

/* No heap: newlib-nano's snprintf references realloc (only for growing asprintf buffers, never
 * for snprintf into a fixed buffer); the allocator is linked but can never get memory. */
#include <errno.h>
#include <stddef.h>
void *_sbrk(ptrdiff_t increment);
void *_sbrk(ptrdiff_t increment)
{
    (void)increment;
    errno = ENOMEM;
    return (void *)-1;
}
