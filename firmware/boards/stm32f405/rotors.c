/* STM32F405 board, hal/rotors.h: TIM3 channels 1-4 (PC6-PC9, AF2) in PWM mode 1 at 400 Hz with a
 * 1 us tick (RM0090 18.3.9, 18.4.7 CCMR, 18.4.9 CCER), for bidirectional ESCs: 1000 us = -1,
 * 1500 us = stop, 2000 us = +1. Starts at the stop pulse. In HIL mode the commands also go out as
 * HIL_ACTUATOR_CONTROLS (modules/hil.h). */
#include "hal/rotors.h"

#include "board.h"
#include "hal/clock.h"
#include "modules/hil.h"

void board_rotors_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOC;
    RCC->APB1ENR |= RCC_APB1_TIM3;
    for (uint32_t pin = 6; pin <= 9; pin++) board_gpio_af(GPIOC, pin, 2);
    TIM3->CR1 = 0;
    TIM3->PSC = BOARD_TIM_APB1_HZ / 1000000u - 1u;   /* 1 MHz */
    TIM3->ARR = BOARD_PWM_PERIOD_US - 1u;
    /* OCxM = 110 (PWM mode 1), OCxPE (preload) for channels 1, 2 (CCMR1) and 3, 4 (CCMR2) */
    TIM3->CCMR1 = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    TIM3->CCMR2 = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    for (int k = 0; k < HAL_ROTOR_COUNT; k++) TIM3->CCR[k] = BOARD_PWM_MID_US;
    TIM3->CCER = (1u << 0) | (1u << 4) | (1u << 8) | (1u << 12);   /* CCxE */
    TIM3->EGR = 1u;                                               /* UG: load the preloads */
    TIM3->CR1 = (1u << 7) | 1u;                                   /* ARPE, CEN */
}

void hal_rotors_write(const float cmd[HAL_ROTOR_COUNT])
{
    float clamped[HAL_ROTOR_COUNT];
    for (int k = 0; k < HAL_ROTOR_COUNT; k++) {
        float c = cmd[k];
        c = c > 1.0f ? 1.0f : (c < -1.0f ? -1.0f : (c == c ? c : 0.0f));   /* NaN: stop */
        clamped[k] = c;
        float half_span = (float)(BOARD_PWM_MAX_US - BOARD_PWM_MIN_US) * 0.5f;
        TIM3->CCR[k] = (uint32_t)((float)BOARD_PWM_MID_US + c * half_span + 0.5f);
    }
    if (hil_active()) hil_rotors_output(clamped, hal_time_us());
}
