/* Benchmark driver for the cost of MAVLink 2 signing on the firmware's link (DESIGN.md contract 6):
 * boots the firmware on the host board, keys it over the wired port (SETUP_SIGNING) unless run as
 * "unsigned", arms it, then runs N main-loop iterations, each with one BLIMP_SETPOINT arriving on
 * the radio (signed with the key when keyed) and the telemetry going out (signed when keyed).
 * bench/bench_firmware_loop.py counts the instructions of bench_iteration with callgrind. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <blimp/mavlink.h>

#include "boards/host/host_board.h"
#include "modules/commander.h"
#include "modules/fw.h"

#define TS_2026 (12ull * 365u * 24u * 3600u * 100000u) /* [10 us since 2015-01-01] */

static uint8_t packet[MAVLINK_MAX_PACKET_LEN];
static uint16_t packet_len;
static uint64_t now_us = 1000000;
static mavlink_signing_t gcs_signing;

/* The ground station's side, not counted: one setpoint, signed when keyed. */
static void make_setpoint(uint32_t k)
{
    mavlink_message_t msg;
    gcs_signing.timestamp = TS_2026 + now_us / 10u + 1u;
    mavlink_msg_blimp_setpoint_pack_chan(255, 190, MAVLINK_COMM_0, &msg, k, 1, 1, BLIMP_SETPOINT_MODE_FOLLOWER,
                                         0.02f, 0.0f, 0.001f, 0.05f, 1.2f, (uint16_t)k);
    packet_len = mavlink_msg_to_send_buffer(packet, &msg);
}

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
    while (host_serial_take(0, out, sizeof out) > 0 || host_serial_take(1, out, sizeof out) > 0) {
    }
}

int main(int argc, char **argv)
{
    uint32_t n = argc > 1 ? (uint32_t)strtoul(argv[1], NULL, 10) : 1000;
    bool keyed = !(argc > 2 && strcmp(argv[2], "unsigned") == 0);
    host_board_reset();
    host_set_battery_v(4.0f);
    host_set_time_us(now_us);
    fw_init(now_us);
    if (keyed) {
        uint8_t key[32];
        for (int i = 0; i < 32; i++) key[i] = (uint8_t)(i + 1);
        mavlink_message_t msg;
        mavlink_msg_setup_signing_pack_chan(255, 190, MAVLINK_COMM_1, &msg, 1, 1, key, TS_2026);
        packet_len = mavlink_msg_to_send_buffer(packet, &msg);
        host_serial_inject(1, packet, packet_len);
        memcpy(gcs_signing.secret_key, key, sizeof key);
        gcs_signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
        mavlink_get_channel_status(MAVLINK_COMM_0)->signing = &gcs_signing;
    }
    for (uint32_t k = 0; k < 300; k++) {   /* filters settle, before arming */
        make_setpoint(k);
        bench_iteration(k);
    }
    commander_arm(true, now_us);
    for (uint32_t k = 0; k < n; k++) {
        make_setpoint(k);
        bench_iteration(k);
    }
    extern bool link_signing_active(void);
    printf("ran %u iterations, signing %s\n", n, link_signing_active() ? "on" : "off");
    return link_signing_active() == keyed ? 0 : 1;
}
