/* HAL: the battery voltage (ADC through a divider on the real board). */
#pragma once

/* [V] latest battery voltage; a negative value means no reading. */
float hal_battery_voltage_v(void);
