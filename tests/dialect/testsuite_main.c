/* Runs mavgen's generated testsuite.h for the blimp dialect (and common.xml, which it includes):
 * every message is packed, encoded and sent through the convenience API, parsed back byte by byte,
 * and compared field by field by the generated code. Exit status 0 only when no assertion failed
 * and every channel received messages. Built with -Wall -Wextra -Werror (packed-member off). */
#include <stdio.h>
#include <stdint.h>

#define MAVLINK_USE_CONVENIENCE_FUNCTIONS
#define MAVLINK_COMM_NUM_BUFFERS 2

#include <mavlink_types.h>
static mavlink_system_t mavlink_system = {42, 11};
static mavlink_message_t last_msg;
static unsigned long assert_failures;
static unsigned long received[MAVLINK_COMM_NUM_BUFFERS];

#define MAVLINK_ASSERT(x) do { if (!(x)) { \
    fprintf(stderr, "MAVLINK_ASSERT failed: %s (%s:%d)\n", #x, __FILE__, __LINE__); \
    assert_failures++; } } while (0)

static void comm_send_ch(mavlink_channel_t chan, uint8_t c);
#define MAVLINK_SEND_UART_BYTES(chan, buf, len) do { \
    for (uint16_t _i = 0; _i < (len); _i++) comm_send_ch((chan), (buf)[_i]); } while (0)

#include <blimp/mavlink.h>
#include <blimp/testsuite.h>

static void comm_send_ch(mavlink_channel_t chan, uint8_t c)
{
    mavlink_status_t status;
    if (mavlink_parse_char(chan, c, &last_msg, &status)) {
        received[chan]++;
    }
}

int main(void)
{
    mavlink_test_all(mavlink_system.sysid, mavlink_system.compid, &last_msg);
    printf("received %lu on channel 0, %lu on channel 1, %lu assertion failures\n",
           received[0], received[1], assert_failures);
    return (assert_failures == 0 && received[0] > 0 && received[1] > 0) ? 0 : 1;
}
