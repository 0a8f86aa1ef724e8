/* STM32F405 board: main(). Brings up clocks, serial, sensors, rotors, battery ADC and the watchdog,
 * calls fw_init once, then fw_step at fw_loop_period_us() (fw.h), sleeping (WFI) between steps and
 * kicking the watchdog after each. board_loop keeps the cost of each step in core cycles for the
 * benchmark (bench/bench_firmware_qemu.py reads it through QEMU's monitor). */
#include "board.h"
#include "hal/clock.h"
#include "modules/fw.h"

/* Read by bench/bench_firmware_qemu.py (by symbol): do not rename. */
volatile struct {
    uint32_t steps;          /* fw_step calls */
    uint32_t last_cycles;    /* [SYSCLK cycles] of the latest fw_step */
    uint32_t max_cycles;
    uint64_t sum_cycles;
} board_loop;

int main(void)
{
    board_clock_init();
    board_serial_init();
    board_rotors_init();
    board_battery_init();
    board_imu_init();
    board_altimeter_init();
    board_watchdog_start();

    uint64_t now = hal_time_us();
    fw_init(now);
    uint64_t next = now;
    for (;;) {
        now = hal_time_us();
        if ((int64_t)(now - next) >= 0) {
            uint32_t period = fw_loop_period_us();
            next += period;
            if ((int64_t)(now - next) > (int64_t)period) next = now + period;   /* fell behind: resync */
            uint32_t c0 = board_cycles();
            fw_step(now);
            uint32_t cycles = board_cycles() - c0;
            board_loop.steps++;
            board_loop.last_cycles = cycles;
            if (cycles > board_loop.max_cycles) board_loop.max_cycles = cycles;
            board_loop.sum_cycles += cycles;
            board_watchdog_kick();
        }
        __asm volatile("wfi");
    }
}
