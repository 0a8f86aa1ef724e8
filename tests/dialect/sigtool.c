/* MAVLink 2 signing on the C side of the generated dialect, for the interop tests.
 *   sigtool verify KEYHEX   reads packets on stdin with signing required; prints one line per
 *                           packet: "OK <msgid> <sysid>" or "REJECT <msgid> <signing status>".
 *                           Unsigned packets pass only for HEARTBEAT (the accept-unsigned callback,
 *                           which the library also consults for packets with a bad signature).
 *   sigtool sign KEYHEX TS  writes three signed BLIMP_SETPOINT packets (sysid 1, link id 3), the
 *                           first with signing timestamp TS (10 us units since 2015-01-01). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <blimp/mavlink.h>

static int parse_key(const char *hex, uint8_t key[32])
{
    if (strlen(hex) != 64) return -1;
    for (int i = 0; i < 32; i++) {
        unsigned v;
        if (sscanf(hex + 2 * i, "%2x", &v) != 1) return -1;
        key[i] = (uint8_t)v;
    }
    return 0;
}

static bool accept_unsigned(const mavlink_status_t *status, uint32_t msgid)
{
    (void)status;
    return msgid == MAVLINK_MSG_ID_HEARTBEAT;
}

static const char *status_name(uint8_t s)
{
    switch (s) {
    case MAVLINK_SIGNING_STATUS_OK: return "OK";
    case MAVLINK_SIGNING_STATUS_BAD_SIGNATURE: return "BAD_SIGNATURE";
    case MAVLINK_SIGNING_STATUS_NO_STREAMS: return "NO_STREAMS";
    case MAVLINK_SIGNING_STATUS_TOO_MANY_STREAMS: return "TOO_MANY_STREAMS";
    case MAVLINK_SIGNING_STATUS_OLD_TIMESTAMP: return "OLD_TIMESTAMP";
    case MAVLINK_SIGNING_STATUS_REPLAY: return "REPLAY";
    default: return "UNSIGNED";
    }
}

static int verify(const uint8_t key[32])
{
    static mavlink_signing_t signing;
    static mavlink_signing_streams_t streams;
    mavlink_status_t *st = mavlink_get_channel_status(MAVLINK_COMM_0);
    memcpy(signing.secret_key, key, 32);
    signing.accept_unsigned_callback = accept_unsigned;
    st->signing = &signing;
    st->signing_streams = &streams;
    mavlink_message_t msg;
    mavlink_status_t out;
    memset(&msg, 0, sizeof msg);
    int c;
    while ((c = getchar()) != EOF) {
        signing.last_status = 0xff;
        if (mavlink_parse_char(MAVLINK_COMM_0, (uint8_t)c, &msg, &out)) {
            printf("OK %u %u\n", (unsigned)msg.msgid, (unsigned)msg.sysid);
        } else if (st->parse_error != 0) {
            /* parse_error is cleared at every byte and set by the byte that ended a rejected
             * packet (bad CRC, bad signature, unsigned). */
            mavlink_message_t *rx = mavlink_get_channel_buffer(MAVLINK_COMM_0);
            printf("REJECT %u %s\n", (unsigned)rx->msgid, status_name(signing.last_status));
        }
    }
    return 0;
}

static int sign(const uint8_t key[32], uint64_t ts)
{
    static mavlink_signing_t signing;
    mavlink_status_t *st = mavlink_get_channel_status(MAVLINK_COMM_0);
    memcpy(signing.secret_key, key, 32);
    signing.link_id = 3;
    signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
    signing.timestamp = ts;
    st->signing = &signing;
    for (int i = 0; i < 3; i++) {
        mavlink_message_t msg;
        uint8_t buf[MAVLINK_MAX_PACKET_LEN];
        mavlink_msg_blimp_setpoint_pack_chan(1, 190, MAVLINK_COMM_0, &msg, 1000u + (uint32_t)i,
                                             2, 1, BLIMP_SETPOINT_MODE_OPERATOR, 0.25f * (float)i,
                                             -0.5f, 0.125f, 0.0f, 1.5f, (uint16_t)(40 + i));
        uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
        fwrite(buf, 1, n, stdout);
    }
    return 0;
}

int main(int argc, char **argv)
{
    uint8_t key[32];
    if (argc >= 3 && parse_key(argv[2], key) == 0) {
        if (strcmp(argv[1], "verify") == 0) return verify(key);
        if (strcmp(argv[1], "sign") == 0 && argc == 4) return sign(key, strtoull(argv[3], NULL, 10));
    }
    fprintf(stderr, "usage: sigtool verify KEYHEX | sigtool sign KEYHEX TIMESTAMP\n");
    return 2;
}
