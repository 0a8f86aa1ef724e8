/* HAL: whole-system services. */
#pragma once

/* Restart the firmware (on the host board: flags the reboot for the harness). Does not return on
 * real hardware. */
void hal_system_reboot(void);
