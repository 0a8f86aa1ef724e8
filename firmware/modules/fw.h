/* The firmware's entry points, called by a board: fw_init() once at boot, then fw_step() at the
 * loop rate (parameter LOOP_RATE_HZ). All time comes in as now_us (DESIGN.md contract 3). */
#pragma once
#include <stdint.h>

void fw_init(uint64_t now_us);
/* One main-loop iteration: read sensors, estimate, handle the link, control, mix, output. */
void fw_step(uint64_t now_us);
/* [us] the main-loop period the board should keep, from LOOP_RATE_HZ. */
uint32_t fw_loop_period_us(void);
