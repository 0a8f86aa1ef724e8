/* HAL: the rotor outputs (ESC/PWM). Commands are normalised thrust in [-1, 1]; 0 is stopped.
 * Default airframe order: left, right (horizontal), front, rear (vertical). */
#pragma once

#define HAL_ROTOR_COUNT 4

/* Apply one command per rotor. Values outside [-1, 1] are clamped by the board. */
void hal_rotors_write(const float cmd[HAL_ROTOR_COUNT]);
