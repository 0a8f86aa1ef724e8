/* STM32F405 board, hal/battery.h: ADC1 channel 10 (PC0) through the divider of board.h, one
 * software-started 12-bit conversion per call, 480-cycle sampling (RM0090 13.3.5, 13.13), low-pass
 * filtered. Never waits: each call takes the conversion the previous call started, if it ended
 * (EOC), and starts the next. QEMU's ADC never sets EOC: no reading there (-1), as in HIL mode. */
#include "hal/battery.h"

#include "board.h"
#include "modules/hil.h"

static float battery_v = -1.0f;
static bool started;

void board_battery_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOC;
    RCC->APB2ENR |= RCC_APB2_ADC1;
    GPIOC->MODER |= 3u << (2u * 0u);           /* PC0 analog */
    ADC_COMMON_CCR = 1u << 16;                 /* ADCCLK = PCLK2 / 4 = 21 MHz */
    ADC1->CR1 = 0;                             /* 12 bits */
    ADC1->SMPR1 = 7u << (3u * (BOARD_ADC_BATTERY_CHANNEL - 10u));   /* 480 cycles */
    ADC1->SQR1 = 0;                            /* one conversion */
    ADC1->SQR3 = BOARD_ADC_BATTERY_CHANNEL;
    ADC1->CR2 = ADC_CR2_ADON;
}

float hal_battery_voltage_v(void)
{
    if (hil_active()) return -1.0f;
    if (started && (ADC1->SR & ADC_SR_EOC)) {
        float v = (float)(ADC1->DR & 0xFFFu) * BOARD_BATTERY_SCALE;   /* reading DR clears EOC */
        battery_v = battery_v < 0.0f ? v : battery_v + 0.1f * (v - battery_v);
    }
    ADC1->CR2 |= ADC_CR2_SWSTART;   /* the next call reads it: no wait in the loop */
    started = true;
    return battery_v;
}
