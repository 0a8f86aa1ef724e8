/* Benchmark driver for the firmware main loop on the host board: boots the firmware, arms it,
 * then runs N iterations of bench_iteration(): one BLIMP_SETPOINT arrives on the radio port, new
 * IMU and altimeter samples, one fw_step (estimation + link + failsafe + control + mixer).
 * bench/bench_firmware_loop.py counts the instructions of bench_iteration with callgrind. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <blimp/mavlink.h>

#include "boards/host/host_board.h"
#include "modules/commander.h"
#include "modules/fw.h"

static uint8_t packet[MAVLINK_MAX_PACKET_LEN];
static uint16_t packet_len;
static uint64_t now_us = 1000000;

/* Kept out of line so callgrind can count exactly this function (--toggle-collect). */
__attribute__((noinline)) void bench_iteration(uint32_t k)
{
    now_us += 10000;
    host_set_time_us(now_us);
    host_serial_inject(0, packet, packet_len);
    const float gyro[3] = {0.001f * (float)(k % 7), -0.002f, 0.01f};
    const float accel[3] = {0.05f, -0.02f, -9.80665f};
    host_set_imu(gyro, accel, true);
    host_set_altimeter(1.0f + 0.001f * (float)(k % 5), true);
    fw_step(now_us);
    uint8_t out[512];
    while (host_serial_take(0, out, sizeof out) > 0) {
    }
}

int main(int argc, char **argv)
{
    uint32_t n = argc > 1 ? (uint32_t)strtoul(argv[1], NULL, 10) : 1000;
    host_board_reset();
    host_set_battery_v(4.0f);
    host_set_time_us(now_us);
    fw_init(now_us);
    mavlink_message_t msg;
    mavlink_msg_blimp_setpoint_pack(255, 190, &msg, 0, 1, 1, BLIMP_SETPOINT_MODE_FOLLOWER,
                                    0.02f, 0.0f, 0.001f, 0.05f, 1.2f, 0);
    packet_len = mavlink_msg_to_send_buffer(packet, &msg);
    for (uint32_t k = 0; k < 300; k++) bench_iteration(k);   /* filters settle, before arming */
    commander_arm(true, now_us);
    for (uint32_t k = 0; k < n; k++) bench_iteration(k);
    printf("ran %u iterations\n", n);
    return 0;
}
