/* What a general ground control station (QGroundControl, MAVProxy) asks of a blimp beyond our own
 * protocol (docs/mavlink-tools.md "QGroundControl"): the standard modes protocol (AVAILABLE_MODES,
 * CURRENT_MODE, MAV_CMD_DO_SET_STANDARD_MODE, MAV_CMD_DO_SET_MODE), PROTOCOL_VERSION, an empty
 * mission (MISSION_COUNT 0), and BATTERY_STATUS and ALTITUDE sent with each HEARTBEAT. The link
 * (link.c) authenticates every frame first and calls in here; frames go out through link_send(). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

struct __mavlink_message;        /* mavlink_message_t, from the generated headers (link.c, gcs.c) */
struct __mavlink_command_long_t; /* mavlink_command_long_t */

/* A COMMAND_LONG the link does not serve itself: the MAV_RESULT to acknowledge it with, or -1 when
 * it is not ours either. An answer it asks for (PROTOCOL_VERSION, AVAILABLE_MODES, ...) goes out
 * at gcs_after_ack(), after the COMMAND_ACK. */
int gcs_command(const struct __mavlink_command_long_t *c, uint64_t now_us);
void gcs_after_ack(uint8_t port);
/* An authenticated message for this blimp the link does not serve: true when handled here. */
bool gcs_handle_message(uint8_t port, const struct __mavlink_message *msg);
/* With every HEARTBEAT on a port that streams telemetry: BATTERY_STATUS, ALTITUDE, CURRENT_MODE
 * (in the same main-loop iteration, so no new radio frame: docs/firmware.md "Telemetry"). */
void gcs_heartbeat_extras(uint8_t port, uint64_t now_us);
