/* Start-up for the STM32F405 (Cortex-M4F): the vector table (RM0090 table 61, 82 IRQs), the image
 * header, and the reset handler, which enables the FPU (CPACR CP10/CP11, ARMv7-M ARM B3.2.20) before
 * any C runs, then copies .data, clears .bss and calls main(). Unused vectors go to a handler that
 * waits for the watchdog. */
#include <stdint.h>

#include "board.h"
#include "image.h"
#include "image_info.h"   /* generated: IMAGE_FW_VERSION, IMAGE_DIALECT_CRC */

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void board_c_start(void);
void Default_Handler(void);
void SysTick_Handler(void);
void USART1_IRQHandler(void);
void USART2_IRQHandler(void);

void Default_Handler(void)
{
    for (;;) { }   /* the independent watchdog resets the chip */
}

__attribute__((naked, noreturn)) void Reset_Handler(void)
{
    __asm volatile(
        "ldr r0, =0xE000ED88\n"     /* SCB->CPACR */
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n" /* CP10, CP11: full access */
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "ldr r0, =_estack\n"
        "mov sp, r0\n"
        "b board_c_start\n");
}

void board_c_start(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    SCB_VTOR = BOARD_FLASH_BASE;
    (void)main();
    for (;;) { }
}

#define WEAK_DEFAULT __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) WEAK_DEFAULT;
void HardFault_Handler(void) WEAK_DEFAULT;
void MemManage_Handler(void) WEAK_DEFAULT;
void BusFault_Handler(void) WEAK_DEFAULT;
void UsageFault_Handler(void) WEAK_DEFAULT;
void SVC_Handler(void) WEAK_DEFAULT;
void DebugMon_Handler(void) WEAK_DEFAULT;
void PendSV_Handler(void) WEAK_DEFAULT;

typedef void (*vector_t)(void);
#define IRQ_COUNT 82u

/* Every slot defaults to Default_Handler; the used ones are named after it. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Woverride-init"
__attribute__((section(".isr_vector"), used)) static const vector_t vectors[16 + IRQ_COUNT] = {
    [2 ... 16 + IRQ_COUNT - 1] = Default_Handler,
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [7] = 0, [8] = 0, [9] = 0, [10] = 0, /* reserved */
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [13] = 0, /* reserved */
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16 + IRQ_USART1] = USART1_IRQHandler,
    [16 + IRQ_USART2] = USART2_IRQHandler,
};
#pragma GCC diagnostic pop

__attribute__((section(".image_header"), used)) const image_header_t image_header = {
    .magic = IMAGE_MAGIC,
    .header_version = IMAGE_HEADER_VERSION,
    .board_id = BOARD_ID,
    .chip_id = BOARD_CHIP_ID,
    .fw_version = IMAGE_FW_VERSION,
    .dialect_crc = IMAGE_DIALECT_CRC,
    .load_address = BOARD_FLASH_BASE,
    .image_size = 0,   /* written by tools/flash/image.py after the link */
    .image_crc = 0,
    .keep_start = BOARD_STORAGE_A,
    .keep_end = BOARD_STORAGE_B + BOARD_STORAGE_SECTOR_BYTES,
    .flags = 0,
};
