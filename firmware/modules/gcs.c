/* General ground control stations (see gcs.h): MAVLink's standard modes protocol
 * (https://mavlink.io/en/services/standard_modes.html), PROTOCOL_VERSION (the MAVLink 2 handshake),
 * the mission protocol's empty answer, BATTERY_STATUS and ALTITUDE. Our modes are the setpoint
 * modes (docs/firmware.md "Modes"); custom_mode is BLIMP_SETPOINT_MODE everywhere. A command may
 * select HOLD only; OPERATOR and FOLLOWER are flown by the setpoint stream, never by a command. */
#include "gcs.h"

#include <math.h>
#include <string.h>

#include "commander.h"
#include "hal/serial.h"
#include "link.h"
#include "vehicle.h"

#define MAVLINK_COMM_NUM_BUFFERS HAL_SERIAL_PORTS
#include <blimp/mavlink.h>

#define GCS_MODE_NOT_USER_SELECTABLE 2u /* MAV_MODE_PROPERTY_NOT_USER_SELECTABLE (development.xml) */

typedef struct {
    vehicle_mode_t mode;     /* = custom_mode */
    uint8_t standard_mode;   /* MAV_STANDARD_MODE */
    uint32_t properties;
    const char *name;
} gcs_mode_t;

/* HOLD holds the height and sets no horizontal force: MAVLink's altitude hold with centred sticks.
 * OPERATOR and FOLLOWER need the ground station's setpoint stream, so no menu should offer them. */
static const gcs_mode_t modes[] = {
    {VEHICLE_MODE_HOLD, MAV_STANDARD_MODE_ALTITUDE_HOLD, 0u, "HOLD"},
    {VEHICLE_MODE_OPERATOR, MAV_STANDARD_MODE_NON_STANDARD, GCS_MODE_NOT_USER_SELECTABLE, "OPERATOR"},
    {VEHICLE_MODE_FOLLOWER, MAV_STANDARD_MODE_NON_STANDARD, GCS_MODE_NOT_USER_SELECTABLE, "FOLLOWER"},
};
#define GCS_MODE_COUNT (sizeof modes / sizeof modes[0])

static struct {
    uint32_t reply_msgid;    /* 0: none pending (HEARTBEAT is never a reply of ours) */
    uint8_t reply_index;     /* AVAILABLE_MODES: 1-based index, 0 = all */
} G;

static uint8_t standard_of(vehicle_mode_t mode)
{
    for (unsigned k = 0; k < GCS_MODE_COUNT; k++) {
        if (modes[k].mode == mode) return modes[k].standard_mode;
    }
    return MAV_STANDARD_MODE_NON_STANDARD;
}

/* The one mode a command may select: HOLD, applied as a HOLD setpoint, so it stands until the next
 * BLIMP_SETPOINT (the stream's mode wins, as before) and the setpoint timeout runs from now. */
static int set_mode(vehicle_mode_t mode, uint64_t now_us)
{
    if (mode != VEHICLE_MODE_HOLD) return MAV_RESULT_DENIED; /* a stream mode: fly it by BLIMP_SETPOINT */
    const commander_setpoint_t hold = {.mode = VEHICLE_MODE_HOLD};
    return commander_setpoint(&hold, now_us) == COMMANDER_OK ? MAV_RESULT_ACCEPTED : MAV_RESULT_FAILED;
}

static bool is_whole(float v, float lo, float hi) { return v >= lo && v <= hi && v == floorf(v); }

int gcs_command(const mavlink_command_long_t *c, uint64_t now_us)
{
    switch (c->command) {
    case MAV_CMD_DO_SET_STANDARD_MODE:
        /* "If the specified mode is not supported, the vehicle should ACK with MAV_RESULT_FAILED" */
        if (c->param1 == (float)MAV_STANDARD_MODE_ALTITUDE_HOLD) return set_mode(VEHICLE_MODE_HOLD, now_us);
        return MAV_RESULT_FAILED;
    case MAV_CMD_DO_SET_MODE: /* param1 base mode, param2 custom_mode (MAVProxy's "mode HOLD") */
        /* the base mode is a byte of flags: anything else (negative, NaN, inf) is refused before
         * the cast, which would be undefined for it (found by the link fuzzers) */
        if (!is_whole(c->param1, 0.0f, 255.0f) || !((uint32_t)c->param1 & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED))
            return MAV_RESULT_DENIED;
        if (!is_whole(c->param2, 0.0f, (float)(GCS_MODE_COUNT - 1u))) return MAV_RESULT_FAILED;
        return set_mode((vehicle_mode_t)(int)c->param2, now_us);
    case MAV_CMD_REQUEST_MESSAGE: {
        float id = c->param1;
        if (id == (float)MAVLINK_MSG_ID_PROTOCOL_VERSION) G.reply_msgid = MAVLINK_MSG_ID_PROTOCOL_VERSION;
        else if (id == (float)MAVLINK_MSG_ID_CURRENT_MODE) G.reply_msgid = MAVLINK_MSG_ID_CURRENT_MODE;
        else if (id == (float)MAVLINK_MSG_ID_BATTERY_STATUS) G.reply_msgid = MAVLINK_MSG_ID_BATTERY_STATUS;
        else if (id == (float)MAVLINK_MSG_ID_ALTITUDE) G.reply_msgid = MAVLINK_MSG_ID_ALTITUDE;
        else if (id == (float)MAVLINK_MSG_ID_AVAILABLE_MODES) {
            if (!is_whole(c->param2, 0.0f, (float)GCS_MODE_COUNT)) return MAV_RESULT_DENIED;
            G.reply_msgid = MAVLINK_MSG_ID_AVAILABLE_MODES;
            G.reply_index = (uint8_t)c->param2;
        } else return -1;
        return MAV_RESULT_ACCEPTED;
    }
    case MAV_CMD_REQUEST_PROTOCOL_VERSION:
        G.reply_msgid = MAVLINK_MSG_ID_PROTOCOL_VERSION;
        return MAV_RESULT_ACCEPTED;
    default:
        return -1;
    }
}

static void send_protocol_version(uint8_t port)
{
    static const uint8_t none[8] = {0};
    mavlink_message_t msg;
    mavlink_msg_protocol_version_pack_chan(0, 0, port, &msg, 200, 100, 200, none, none);
    link_send(port, &msg);
}

static void send_available_mode(uint8_t port, unsigned k)
{
    char name[MAVLINK_MSG_AVAILABLE_MODES_FIELD_MODE_NAME_LEN];
    memset(name, 0, sizeof name);
    strncpy(name, modes[k].name, sizeof name - 1u);
    mavlink_message_t msg;
    /* the name goes with the standard mode too: "should be omitted" is advice, and a station that
     * does not map standard modes then still shows our word for it */
    mavlink_msg_available_modes_pack_chan(0, 0, port, &msg, (uint8_t)GCS_MODE_COUNT, (uint8_t)(k + 1u),
                                          modes[k].standard_mode, (uint32_t)modes[k].mode, modes[k].properties,
                                          name);
    link_send(port, &msg);
}

static void send_current_mode(uint8_t port)
{
    const vehicle_status_t *v = vehicle_status();
    /* intended: what the stream (or a command) last asked; in force: what flies, HOLD in a failsafe */
    mavlink_message_t msg;
    mavlink_msg_current_mode_pack_chan(0, 0, port, &msg, standard_of(v->mode), (uint32_t)v->mode,
                                       (uint32_t)commander_requested_mode());
    link_send(port, &msg);
}

static void send_battery(uint8_t port)
{
    const vehicle_status_t *v = vehicle_status();
    uint16_t cells[10], ext[4] = {0};
    for (int k = 0; k < 10; k++) cells[k] = UINT16_MAX; /* not measured */
    /* the pack's voltage in the first cell field, as MAVLink allows for a battery without cell taps */
    cells[0] = v->battery_v >= 0.0f && v->battery_v < 65.0f ? (uint16_t)(v->battery_v * 1000.0f) : UINT16_MAX;
    uint8_t charge = (v->failsafe & BLIMP_FAILSAFE_LOW_BATTERY) ? MAV_BATTERY_CHARGE_STATE_LOW
                                                                : MAV_BATTERY_CHARGE_STATE_OK;
    mavlink_message_t msg;
    mavlink_msg_battery_status_pack_chan(0, 0, port, &msg, 0, MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO,
                                         INT16_MAX, cells, -1, -1, -1, -1, 0, charge, ext, 0, 0);
    link_send(port, &msg);
}

static void send_altitude(uint8_t port, uint64_t now_us)
{
    const vehicle_status_t *v = vehicle_status();
    /* height above the floor [m]: the floor is home and terrain indoors; no AMSL without a barometer */
    float h = v->height_m, clearance = v->range_m >= 0.0f ? v->range_m : -1.0f;
    mavlink_message_t msg;
    mavlink_msg_altitude_pack_chan(0, 0, port, &msg, now_us, h, NAN, h, h, h, clearance);
    link_send(port, &msg);
}

void gcs_after_ack(uint8_t port)
{
    uint32_t id = G.reply_msgid;
    G.reply_msgid = 0;
    switch (id) {
    case MAVLINK_MSG_ID_PROTOCOL_VERSION: send_protocol_version(port); break;
    case MAVLINK_MSG_ID_CURRENT_MODE: send_current_mode(port); break;
    case MAVLINK_MSG_ID_BATTERY_STATUS: send_battery(port); break;
    case MAVLINK_MSG_ID_ALTITUDE: send_altitude(port, vehicle_status()->time_us); break;
    case MAVLINK_MSG_ID_AVAILABLE_MODES:
        for (unsigned k = 0; k < GCS_MODE_COUNT; k++) {
            if (G.reply_index == 0u || G.reply_index == k + 1u) send_available_mode(port, k);
        }
        break;
    default: break;
    }
}

bool gcs_handle_message(uint8_t port, const mavlink_message_t *msg)
{
    if (msg->msgid != MAVLINK_MSG_ID_MISSION_REQUEST_LIST) return false;
    mavlink_mission_request_list_t r;
    mavlink_msg_mission_request_list_decode(msg, &r);
    if (r.target_system != link_sysid()) return true;
    /* no mission of any type: the transfer ends at once (QGroundControl waits for it at connect) */
    mavlink_message_t out;
    mavlink_msg_mission_count_pack_chan(0, 0, port, &out, msg->sysid, msg->compid, 0, r.mission_type);
    link_send(port, &out);
    return true;
}

/* CURRENT_MODE with every second heartbeat (the standard modes protocol's nominal 0.5 Hz), and
 * with the first heartbeat after the mode in force or the mode asked for changed: each heartbeat
 * names the mode in force anyway, and a 1 Hz CURRENT_MODE would take the shared-radio profile of
 * three blimps past its 70 % of a 57600-baud radio (bench/bench_link_budget.py). */
typedef struct {
    bool sent;
    uint8_t beats; /* heartbeats since the last CURRENT_MODE */
    uint8_t in_force, asked;
} mode_sent_t;
static mode_sent_t current_mode_sent[HAL_SERIAL_PORTS];

static void heartbeat_current_mode(uint8_t port)
{
    if (port >= HAL_SERIAL_PORTS) return;
    uint8_t in_force = (uint8_t)vehicle_status()->mode, asked = (uint8_t)commander_requested_mode();
    mode_sent_t *c = &current_mode_sent[port];
    bool changed = !c->sent || c->in_force != in_force || c->asked != asked;
    if (!changed && ++c->beats < 2u) return;
    send_current_mode(port);
    *c = (mode_sent_t){true, 0u, in_force, asked};
}

void gcs_heartbeat_extras(uint8_t port, uint64_t now_us)
{
    send_battery(port);
    send_altitude(port, now_us);
    heartbeat_current_mode(port);
}
