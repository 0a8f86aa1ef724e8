/* The MAVLink 2 link (see link.h): the one translation unit that includes the generated MAVLink
 * headers (STYLE.md). Framing, CRC and signing are the generated library's; this file decides what
 * is obeyed. Signing (DESIGN.md contract 6): with a key, only signed frames with rising timestamps
 * are obeyed; the accept-unsigned callback passes HEARTBEAT only (plus SETUP_SIGNING on the trusted
 * wired port), and the library consults it for bad signatures too, so nothing that steers passes. */
#include "link.h"

#include <math.h>
#include <string.h>

#include "hal/serial.h"
#include "hal/storage.h"
#include "hal/system.h"
#include "commander.h"
#include "gcs.h"
#include "dialect_checksum.h" /* generated: DIALECT_CHECKSUM_BYTES (firmware.mk) */
#include "hil.h"
#include "params.h"
#include "vehicle.h"

#define MAVLINK_COMM_NUM_BUFFERS HAL_SERIAL_PORTS
/* Every signed sender (ground station, and each peer blimp heard on a shared radio) takes a stream
 * slot; when they are full a new stream, such as the ground station after our reboot, is refused. */
#define MAVLINK_MAX_SIGNING_STREAMS 32
/* The library's SHA-256 hook (mavlink_sha256.h: HAVE_MAVLINK_SHA256): its signing and its signature
 * check hash with lib/sha256 (docs/firmware.md "Cost"). Both start every hash with the 32-byte
 * key, so what of the first block depends on the key alone is kept for the key last seen; and the
 * schedule of a padding-only last block (BLIMP_STATE's, HEARTBEAT's) for the lengths last seen. */
#include "lib/crc16.h"
#define HAVE_CRC_ACCUMULATE /* checksum.h's hook: its CRC, by table (lib/crc16.h) */
static inline void crc_accumulate(uint8_t data, uint16_t *crcAccum) { *crcAccum = crc16_mcrf4xx_step(*crcAccum, data); }
#include "lib/sha256.h"
#define HAVE_MAVLINK_SHA256
typedef sha256_ctx_t mavlink_sha256_ctx;
static sha256_prefix32_t key_rounds;
static bool key_rounds_valid;
static sha256_pad_cache_t pad_cache;
/* The 32 bytes equal, compared a word at a time. */
static inline bool same_key(const uint8_t *a, const void *b)
{
    uint32_t x[8], y[8], d = 0;
    memcpy(x, a, sizeof x);
    memcpy(y, b, sizeof y);
    for (int k = 0; k < 8; k++) d |= x[k] ^ y[k];
    return d == 0u;
}
static inline void mavlink_sha256_init(mavlink_sha256_ctx *m) { sha256_init(m); }
static inline void mavlink_sha256_update(mavlink_sha256_ctx *m, const void *v, uint32_t len)
{
    if (m->len == 0 && len == 32u) { /* the key (any 32-byte start is hashed the same way) */
        if (!key_rounds_valid || !same_key(key_rounds.bytes, v)) {
            sha256_prefix32(&key_rounds, (const uint8_t *)v);
            key_rounds_valid = true;
        }
        sha256_init_prefix32(m, &key_rounds);
        sha256_use_pad_cache(m, &pad_cache);
        return;
    }
    sha256_update(m, v, len);
}
static inline void mavlink_sha256_final_48(mavlink_sha256_ctx *m, uint8_t result[6]) { sha256_final(m, result, 6); }
/* The library's message-table look-up (mavlink_helpers.h MAVLINK_GET_MSG_ENTRY: a bisection over
 * the dialect's ~230 ids, two or three per received frame) with the entry last found kept: a run of
 * one message (the setpoints) finds it at once. Defined below, with the table. */
#include <mavlink_types.h>
#define MAVLINK_GET_MSG_ENTRY
static const mavlink_msg_entry_t *mavlink_get_msg_entry(uint32_t msgid);
#include <blimp/mavlink.h>

static const mavlink_msg_entry_t *mavlink_get_msg_entry(uint32_t msgid)
{
    static const mavlink_msg_entry_t table[] = MAVLINK_MESSAGE_CRCS;
    static const mavlink_msg_entry_t *last = &table[0];
    if (last->msgid == msgid) return last;
    uint32_t low = 0, high = sizeof table / sizeof table[0] - 1u; /* the library's bisection */
    while (low < high) {
        uint32_t mid = (low + 1u + high) / 2u;
        if (msgid < table[mid].msgid) {
            high = mid - 1u;
            continue;
        }
        if (msgid > table[mid].msgid) {
            low = mid;
            continue;
        }
        low = mid;
        break;
    }
    if (table[low].msgid != msgid) return NULL;
    last = &table[low];
    return last;
}

_Static_assert(LINK_SEVERITY_EMERGENCY == MAV_SEVERITY_EMERGENCY && LINK_SEVERITY_DEBUG == MAV_SEVERITY_DEBUG &&
               LINK_SEVERITY_WARNING == MAV_SEVERITY_WARNING, "LINK_SEVERITY_* must equal MAV_SEVERITY_*");
_Static_assert((int)VEHICLE_MODE_FOLLOWER == (int)BLIMP_SETPOINT_MODE_FOLLOWER, "vehicle modes = dialect modes");

#define LINK_COMPID MAV_COMP_ID_AUTOPILOT1
#define LINK_FW_VERSION 0x00010000u            /* 0.1.0, FIRMWARE_VERSION_TYPE_DEV */
#define LINK_HEARTBEAT_PERIOD_US 1000000u
#define LINK_PARAM_PERIOD_US 20000u            /* PARAM_VALUE pacing of a list: 50 per second */
/* Answers to PARAM_REQUEST_READ / PARAM_SET (PARAM_VALUE, STATUSTEXT) per port: a token bucket, so
 * that a flood of requests cannot crowd heartbeats and telemetry off a 57600-baud radio. A request
 * without a token gets no answer; the parameter protocol's client retries. */
#define LINK_REPLY_RATE_HZ 10.0f
#define LINK_REPLY_BURST 5.0f
#define LINK_RX_BUDGET 1024u                   /* bytes handled per port per iteration */
#define LINK_PARAM_SAVE_DELAY_US 1000000u      /* save parameters this long after the last change */
#define LINK_SAVE_RETRY_US 5000000u            /* after a failed save */
#define LINK_SIGNING_RETRY_US 1000000u         /* after a failed save of the signing timestamp */
#define LINK_REBOOT_DELAY_US 100000u           /* lets the COMMAND_ACK leave before rebooting */
#define LINK_REFUSAL_TEXT_US 1000000u          /* at most one STATUSTEXT per second for refusals */
#define LINK_PORT_IDLE_US 5000000u             /* telemetry streams on the wired port only while it hears
                                                  a frame at least this often (signing costs time) */
/* Signing timestamps [10 us]. The stored timestamp is kept at most half a margin behind the one in
 * use; a boot starts a whole margin above the stored one, so it never goes backwards, and refuses
 * every frame up to half a margin above it: after a power cut those may have been obeyed already. */
#define LINK_TS_MARGIN 1000000u                /* 10 s */
#define LINK_TS_PER_US 10u                     /* 1 timestamp unit = 10 us */
#define LINK_TS_LIMIT (1ull << 47)             /* highest accepted initial timestamp: year 2459 */
#define LINK_SIGNING_MAGIC 0x47495342u         /* "BSIG" */
#define LINK_SIGNING_VERSION 1u
#define LINK_ZERO_RANGE_MIN_M 0.04f            /* DISTANCE_SENSOR limits when ALT_RNG_* are absent */
#define LINK_ZERO_RANGE_MAX_M 4.0f

enum { TEL_HEARTBEAT = 0, TEL_STATE, TEL_ATTITUDE, TEL_DISTANCE, TEL_SYS, TEL_COUNT };

/* The signing slot: key and timestamp, CRC-32 over everything before it. */
typedef struct {
    uint32_t magic;
    uint16_t version;
    uint16_t keyed;           /* 1: key in force; 0: signing cleared */
    uint8_t key[32];
    uint32_t timestamp_lo;    /* [10 us since 2015-01-01] */
    uint32_t timestamp_hi;
    uint32_t crc;
} signing_block_t;

typedef struct {
    bool active;
    uint16_t next;            /* index of the next PARAM_VALUE of a PARAM_REQUEST_LIST */
    uint64_t due_us;
} param_list_t;

static struct {
    bool ready;
    uint8_t sysid;
    uint64_t now_us;
    uint32_t period_us[TEL_COUNT];   /* 0: disabled */
    uint64_t due_us[TEL_COUNT];
    uint32_t params_gen;
    bool params_dirty;
    uint64_t params_changed_us, params_retry_us;
    param_list_t list[HAL_SERIAL_PORTS];
    bool heard[HAL_SERIAL_PORTS];    /* a frame with a good CRC arrived on the port ... */
    uint64_t heard_us[HAL_SERIAL_PORTS]; /* ... last at this time */
    float range_min_m, range_max_m;
    /* signing */
    bool keyed;                      /* a key is in force (library verifies, we sign) */
    bool locked;                     /* the key store was corrupt: obey nothing until a wired SETUP_SIGNING */
    mavlink_signing_t signing;       /* one for both ports: one timestamp, link_id set per frame */
    mavlink_signing_streams_t streams;
    uint64_t ts_base;                /* signing clock = ts_base + now_us / 10 */
    uint64_t ts_floor;               /* signed frames at or below are replays: stored at boot + margin/2 */
    uint64_t ts_stored;
    uint64_t signing_retry_us;       /* after a failed save of the signing slot */
    bool reboot_pending;
    uint64_t reboot_at_us;
    uint64_t refusal_text_us;
    bool refusal_text_sent;
    uint32_t drop_window_rx, drop_window_bad; /* for SYS_STATUS drop_rate_comm */
    float reply_tokens[HAL_SERIAL_PORTS];     /* parameter answers that may go out now */
    uint64_t reply_refill_us;
    link_stats_t stats;
} L;


/* ---- sending ---- */

static uint8_t link_chan(uint8_t port) { return port; } /* MAVLink channel n = serial port n */

static void write_frame(uint8_t port, const mavlink_message_t *msg)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t len = mavlink_msg_to_send_buffer(buf, msg);
    if (hal_serial_write(port, buf, len) == len) L.stats.tx_packets++;
    else L.stats.tx_dropped++;
}

/* Before packing on a port: the signature names the port as its link id. */
static void prepare_chan(uint8_t port) { L.signing.link_id = port; }

static void send_statustext_port(uint8_t port, uint8_t severity, const char *text)
{
    char buf[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
    memset(buf, 0, sizeof buf);
    size_t n = strlen(text);
    memcpy(buf, text, n < MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN ? n : MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN);
    mavlink_message_t msg;
    prepare_chan(port);
    mavlink_msg_statustext_pack_chan(L.sysid, LINK_COMPID, link_chan(port), &msg, severity, buf, 0, 0);
    write_frame(port, &msg);
}

void link_statustext(uint8_t severity, const char *text)
{
    if (!L.ready || !text) return;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) send_statustext_port(p, severity, text);
}

/* A refusal provoked by someone on the link: rate-limited, so it cannot be used to flood the radio. */
static void refusal_text(uint8_t port, const char *text)
{
    if (L.refusal_text_sent && (int64_t)(L.now_us - L.refusal_text_us) < (int64_t)LINK_REFUSAL_TEXT_US) return;
    L.refusal_text_sent = true;
    L.refusal_text_us = L.now_us;
    send_statustext_port(port, MAV_SEVERITY_ERROR, text); /* they name signing: QGC's signing flow stops on ERROR */
}

/* "a" + "b" (+ "c") into a STATUSTEXT-sized buffer. */
static void text3(char *out, size_t cap, const char *a, const char *b, const char *c)
{
    size_t n = 0;
    const char *parts[3] = {a, b, c};
    for (int k = 0; k < 3; k++) {
        for (const char *s = parts[k]; s && *s && n + 1 < cap; s++) out[n++] = *s;
    }
    out[n] = '\0';
}

/* PARAM_VALUE: every value as MAV_PARAM_TYPE_REAL32, the integer ones too (exact: gen_params.py keeps
 * int32 ranges within +-2^24), so that every station decodes it alike (QGroundControl decodes
 * C-cast integers for ArduPilot only; MAVProxy knows no bytewise). params.toml keeps the types. */
static void send_param_value(uint8_t port, param_id_t id)
{
    const param_def_t *def = param_def(id);
    if (!def) return;
    mavlink_message_t msg;
    prepare_chan(port);
    mavlink_msg_param_value_pack_chan(L.sysid, LINK_COMPID, link_chan(port), &msg, def->name, param_get(id),
                                      MAV_PARAM_TYPE_REAL32, PARAM_COUNT, (uint16_t)id);
    write_frame(port, &msg);
}

static uint16_t sat_u16(uint32_t v) { return v > UINT16_MAX ? UINT16_MAX : (uint16_t)v; }

static uint16_t range_cm(float m)
{
    if (!(m >= 0.0f)) return UINT16_MAX; /* NaN or negative: unknown */
    float cm = m * 100.0f + 0.5f;
    return cm >= 65535.0f ? UINT16_MAX - 1u : (uint16_t)cm;
}

static void send_telemetry(uint8_t port, int what)
{
    const vehicle_status_t *v = vehicle_status();
    uint32_t t_ms = (uint32_t)(L.now_us / 1000u);
    mavlink_message_t msg;
    uint8_t chan = link_chan(port);
    prepare_chan(port);
    switch (what) {
    case TEL_HEARTBEAT: {
        uint8_t base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (v->armed ? MAV_MODE_FLAG_SAFETY_ARMED : 0u);
        uint8_t state = v->failsafe ? MAV_STATE_CRITICAL : MAV_STATE_ACTIVE;
        mavlink_msg_heartbeat_pack_chan(L.sysid, LINK_COMPID, chan, &msg, MAV_TYPE_AIRSHIP, MAV_AUTOPILOT_GENERIC,
                                        base, (uint32_t)v->mode, state);
        break;
    }
    case TEL_STATE:
        mavlink_msg_blimp_state_pack_chan(L.sysid, LINK_COMPID, chan, &msg, t_ms, v->roll_rad, v->pitch_rad,
                                          v->yaw_rad, v->roll_rate_rad_s, v->pitch_rate_rad_s, v->yaw_rate_rad_s,
                                          v->height_m, v->climb_rate_m_s, v->accel_bias_m_s2, v->rotor,
                                          v->failsafe, v->loop_time_max_us, v->loop_overruns,
                                          v->setpoints_rejected, (uint8_t)v->mode, v->armed ? 1u : 0u,
                                          v->estimator_health, v->loop_rate_hz);
        break;
    case TEL_ATTITUDE:
        mavlink_msg_attitude_pack_chan(L.sysid, LINK_COMPID, chan, &msg, t_ms, v->roll_rad, v->pitch_rad, v->yaw_rad,
                                       v->roll_rate_rad_s, v->pitch_rate_rad_s, v->yaw_rate_rad_s);
        break;
    case TEL_DISTANCE: {
        const float q[4] = {0.0f, 0.0f, 0.0f, 0.0f}; /* first element 0: orientation quaternion unused */
        mavlink_msg_distance_sensor_pack_chan(L.sysid, LINK_COMPID, chan, &msg, t_ms, range_cm(L.range_min_m),
                                              range_cm(L.range_max_m), range_cm(v->range_m),
                                              MAV_DISTANCE_SENSOR_LASER, 0, MAV_SENSOR_ROTATION_PITCH_270, 255,
                                              0.0f, 0.0f, q, 0);
        break;
    }
    default: {
        uint32_t present = MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV_SYS_STATUS_SENSOR_3D_ACCEL |
                           MAV_SYS_STATUS_SENSOR_LASER_POSITION | MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS |
                           MAV_SYS_STATUS_SENSOR_BATTERY;
        uint32_t health = MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        if (v->estimator_health & BLIMP_ESTIMATOR_ATTITUDE_OK)
            health |= MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV_SYS_STATUS_SENSOR_3D_ACCEL;
        if (v->estimator_health & BLIMP_ESTIMATOR_HEIGHT_OK) health |= MAV_SYS_STATUS_SENSOR_LASER_POSITION;
        if (!(v->failsafe & BLIMP_FAILSAFE_LOW_BATTERY)) health |= MAV_SYS_STATUS_SENSOR_BATTERY;
        /* load [0.1 %]: longest iteration over the period */
        uint16_t load = sat_u16((uint32_t)v->loop_time_max_us * v->loop_rate_hz / 1000u);
        uint16_t mv = v->battery_v >= 0.0f && v->battery_v < 65.0f ? (uint16_t)(v->battery_v * 1000.0f) : UINT16_MAX;
        uint32_t total = L.drop_window_rx + L.drop_window_bad;
        uint16_t drop = total ? (uint16_t)(10000u * (uint64_t)L.drop_window_bad / total) : 0u; /* [c%] */
        L.drop_window_rx = L.drop_window_bad = 0;
        const link_stats_t *s = &L.stats;
        uint32_t rejected = s->rx_bad_crc + s->rx_bad_signature + s->rx_unsigned + s->rx_replay + s->rx_refused;
        /* errors_count1: bad CRC, 2: signature refusals, 3: setpoints refused, 4: loop overruns */
        mavlink_msg_sys_status_pack_chan(L.sysid, LINK_COMPID, chan, &msg, present, present, health, load, mv, -1, -1,
                                         drop, sat_u16(rejected), sat_u16(s->rx_bad_crc),
                                         sat_u16(s->rx_bad_signature + s->rx_unsigned + s->rx_replay + s->rx_refused),
                                         v->setpoints_rejected, v->loop_overruns, 0, 0, 0);
        break;
    }
    }
    write_frame(port, &msg);
}

static void send_autopilot_version(uint8_t port)
{
    static const uint8_t none[8] = {0};
    /* flight_custom_version: the dialect this image was built with, checked by the ground station
     * at connect time (docs/dialect.md "Compatibility"): ASCII, the first 8 hex digits of the
     * checksum, as QGroundControl shows a git hash there. */
    static const char dialect_hex[] = DIALECT_CHECKSUM_HEX;
    uint8_t dialect[8];
    memcpy(dialect, dialect_hex, sizeof dialect);
    static const uint8_t uid2[18] = {0};
    uint64_t caps = MAV_PROTOCOL_CAPABILITY_MAVLINK2; /* parameters: REAL32 only, neither encoding bit */
    mavlink_message_t msg;
    prepare_chan(port);
    mavlink_msg_autopilot_version_pack_chan(L.sysid, LINK_COMPID, link_chan(port), &msg, caps, LINK_FW_VERSION, 0, 0,
                                            0, dialect, none, none, 0, 0, 0, uid2);
    write_frame(port, &msg);
}

static void send_ack(uint8_t port, const mavlink_message_t *req, uint16_t command, uint8_t result)
{
    mavlink_message_t msg;
    prepare_chan(port);
    mavlink_msg_command_ack_pack_chan(L.sysid, LINK_COMPID, link_chan(port), &msg, command, result, 0, 0,
                                      req->sysid, req->compid);
    write_frame(port, &msg);
}

/* ---- signing state ---- */

static uint64_t signing_clock(void) { return L.ts_base + L.now_us / LINK_TS_PER_US; }

static void attach_signing(bool on)
{
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        mavlink_status_t *st = mavlink_get_channel_status(link_chan(p));
        st->signing = on ? &L.signing : NULL;
        st->signing_streams = on ? &L.streams : NULL;
    }
}

static bool save_signing(void)
{
    signing_block_t b;
    memset(&b, 0, sizeof b);
    b.magic = LINK_SIGNING_MAGIC;
    b.version = LINK_SIGNING_VERSION;
    b.keyed = L.keyed ? 1u : 0u;
    memcpy(b.key, L.signing.secret_key, sizeof b.key);
    b.timestamp_lo = (uint32_t)L.signing.timestamp;
    b.timestamp_hi = (uint32_t)(L.signing.timestamp >> 32);
    b.crc = params_crc32(0, &b, (uint32_t)offsetof(signing_block_t, crc));
    bool ok = hal_storage_save(HAL_STORAGE_SIGNING, &b, sizeof b);
    if (ok) {
        L.ts_stored = L.signing.timestamp;
        L.stats.signing_saved++;
    }
    return ok;
}

/* Only callback the library has: which unsigned (or wrongly signed) frames may pass. */
static bool accept_unsigned(const mavlink_status_t *status, uint32_t msgid)
{
    if (msgid == MAVLINK_MSG_ID_HEARTBEAT) return true; /* cannot steer; lets the operator see peers */
    if (msgid != MAVLINK_MSG_ID_SETUP_SIGNING) return false;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        if (status == mavlink_get_channel_status(link_chan(p))) return hal_serial_is_trusted(p);
    }
    return false;
}

static void load_signing(void)
{
    signing_block_t b;
    memset(&L.signing, 0, sizeof L.signing);
    memset(&L.streams, 0, sizeof L.streams);
    L.signing.accept_unsigned_callback = accept_unsigned;
    L.keyed = L.locked = false;
    uint64_t stored = 0;
    if (hal_storage_load(HAL_STORAGE_SIGNING, &b, sizeof b)) {
        bool valid = b.magic == LINK_SIGNING_MAGIC && b.version == LINK_SIGNING_VERSION && b.keyed <= 1u &&
                     b.crc == params_crc32(0, &b, (uint32_t)offsetof(signing_block_t, crc));
        if (!valid) {
            /* Fail closed: a key store we cannot read must not open the radio to anyone. */
            L.keyed = L.locked = true;
            memcpy(L.signing.secret_key, b.key, sizeof b.key);
        } else if (b.keyed) {
            L.keyed = true;
            memcpy(L.signing.secret_key, b.key, sizeof b.key);
            stored = (uint64_t)b.timestamp_lo | ((uint64_t)b.timestamp_hi << 32);
        }
    }
    L.ts_stored = stored;
    L.ts_floor = L.keyed ? stored + LINK_TS_MARGIN / 2u : 0;
    L.signing.timestamp = L.keyed ? stored + LINK_TS_MARGIN : 0;
    L.ts_base = L.signing.timestamp - L.now_us / LINK_TS_PER_US;
    /* Locked: we hold no key we trust, so say so by sending unsigned. */
    L.signing.flags = L.locked ? 0u : MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
    attach_signing(L.keyed);
}

/* The signing clock runs with now_us; a ground station ahead of it moves it forward. */
static void signing_clock_sync(void)
{
    uint64_t clock = signing_clock();
    if (L.signing.timestamp < clock) L.signing.timestamp = clock;
    else L.ts_base += L.signing.timestamp - clock;
}

/* ... and the stored timestamp stays within half a margin of the one in use. */
static void signing_tick(void)
{
    if (!L.keyed) return; /* nothing signs or checks; SETUP_SIGNING syncs the clock itself */
    signing_clock_sync();
    if (L.keyed && !L.locked && L.signing.timestamp > L.ts_stored + LINK_TS_MARGIN / 2u &&
        (int64_t)(L.now_us - L.signing_retry_us) >= 0 && !save_signing())
        L.signing_retry_us = L.now_us + LINK_SIGNING_RETRY_US; /* not an erase attempt every iteration */
}

static uint64_t frame_timestamp(const mavlink_message_t *msg)
{
    uint64_t t = 0; /* 48 bits, little-endian: read as the library's own check reads them */
    memcpy(&t, &msg->signature[1], 6);
    return t;
}

/* ---- handling ---- */

static bool for_us(uint8_t target_system, bool broadcast_ok)
{
    return target_system == L.sysid || (broadcast_ok && target_system == 0u);
}

/* Link activity (the link-lost failsafe's timer) is traffic for this blimp only: addressed to it
 * (its own system id as the target; a swarm message that lists it), and, on a keyed link, signed
 * with the link id the ground station uses for it, its system id (groundstation/link.py). So a
 * relay of another blimp's link, a GCS heartbeat or BLIMP_SWARM_ROLE signed for blimp 2 heard by
 * blimp 1, keeps nothing alive here. Such frames are still obeyed where they apply. */
static void link_activity(const mavlink_message_t *msg, bool addressed)
{
    if (!addressed) return;
    if (L.keyed && msg->signature[0] != L.sysid) return; /* signature[0]: the frame's link id */
    commander_link_activity(L.now_us);
}

static bool role_lists_us(const mavlink_message_t *msg)
{
    mavlink_blimp_swarm_role_t r;
    mavlink_msg_blimp_swarm_role_decode(msg, &r);
    for (uint8_t k = 0; k < r.count && k < 16u; k++) {
        if (r.sysid[k] == L.sysid) return true;
    }
    return false;
}

static void handle_setup_signing(uint8_t port, const mavlink_message_t *msg, bool authenticated)
{
    mavlink_setup_signing_t s;
    mavlink_msg_setup_signing_decode(msg, &s);
    if (!for_us(s.target_system, false)) return;
    bool wired = hal_serial_is_trusted(port);
    if (L.keyed && !wired && !authenticated) {
        L.stats.signing_refused++;
        refusal_text(port, "SETUP_SIGNING refused: sign with the current key");
        return;
    }
    /* Unkeyed, the radio is open to anyone in range: the first to key the blimp would own it. */
    if (!L.keyed && !wired && param_get_i(PARAM_SIG_RADIO_SETUP) == 0) {
        L.stats.signing_refused++;
        refusal_text(port, "SETUP_SIGNING refused: key it over the wire");
        return;
    }
    if (s.initial_timestamp >= LINK_TS_LIMIT) { /* would wrap the 48-bit signature timestamp */
        L.stats.signing_refused++;
        send_statustext_port(port, MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: timestamp out of range");
        return;
    }
    bool clear = true;
    for (int k = 0; k < 32; k++) clear = clear && s.secret_key[k] == 0u;
    memset(&L.streams, 0, sizeof L.streams);
    memcpy(L.signing.secret_key, s.secret_key, sizeof s.secret_key);
    if (wired) {
        /* The trusted port sets the clock, backwards too (undoing a far-future one), and with
         * it the replay floor: what was signed before this key was set is not obeyed. */
        L.signing.timestamp = s.initial_timestamp;
        L.ts_base = s.initial_timestamp - L.now_us / LINK_TS_PER_US;
        L.ts_floor = s.initial_timestamp;
    } else if (s.initial_timestamp > L.signing.timestamp) {
        L.signing.timestamp = s.initial_timestamp; /* over the radio: never back */
    }
    signing_clock_sync();
    L.keyed = !clear;
    L.locked = false;
    L.signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
    attach_signing(L.keyed);
    L.stats.signing_setups++;
    bool saved = save_signing();
    const char *what = clear ? "signing: key cleared, link open" : "signing: key set, signed traffic only";
    link_statustext(saved ? MAV_SEVERITY_NOTICE : MAV_SEVERITY_ERROR, saved ? what : "signing: key NOT saved");
}

/* The payload copied whole, not decoded (a memset and a memcpy of the frame's length): the parser
 * zero-fills a frame shorter than the message, as the decode function would. */
_Static_assert(sizeof(mavlink_blimp_setpoint_t) == MAVLINK_MSG_ID_BLIMP_SETPOINT_LEN, "packed, the whole payload");
static void handle_setpoint(const mavlink_message_t *msg)
{
    mavlink_blimp_setpoint_t m;
    memcpy(&m, _MAV_PAYLOAD(msg), sizeof m);
    if (!for_us(m.target_system, false)) return;
    commander_setpoint_t sp = {
        .mode = (vehicle_mode_t)m.mode, /* the commander refuses unknown modes */
        .force_x_n = m.force_x_n,
        .force_z_n = m.force_z_n,
        .torque_z_nm = m.torque_z_nm,
        .pitch_rad = m.pitch_rad,
        .height_m = m.height_m,
    };
    L.stats.setpoints++;
    (void)commander_setpoint(&sp, L.now_us);
    link_activity(msg, true);
}

static uint8_t command_result(const mavlink_command_long_t *c, bool *then_version, int *then_telemetry)
{
    switch (c->command) {
    case MAV_CMD_COMPONENT_ARM_DISARM:
        if (c->param1 == 1.0f) return commander_arm(true, L.now_us) ? MAV_RESULT_ACCEPTED : MAV_RESULT_DENIED;
        if (c->param1 == 0.0f) return commander_arm(false, L.now_us) ? MAV_RESULT_ACCEPTED : MAV_RESULT_DENIED;
        return MAV_RESULT_DENIED;
    case MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        if (c->param1 != 1.0f) return MAV_RESULT_UNSUPPORTED; /* only "reboot the autopilot" */
        if (vehicle_status()->armed) return MAV_RESULT_DENIED;
        L.reboot_pending = true;
        L.reboot_at_us = L.now_us + LINK_REBOOT_DELAY_US;
        return MAV_RESULT_ACCEPTED;
    case MAV_CMD_PREFLIGHT_CALIBRATION:
        if (c->param1 != 1.0f || c->param2 != 0.0f || c->param3 != 0.0f || c->param4 != 0.0f ||
            c->param5 != 0.0f || c->param6 != 0.0f || c->param7 != 0.0f)
            return MAV_RESULT_UNSUPPORTED; /* gyro only */
        return commander_calibrate_gyro(L.now_us) ? MAV_RESULT_ACCEPTED : MAV_RESULT_DENIED;
    case MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        if (c->param1 != 1.0f) return MAV_RESULT_DENIED;
        *then_version = true;
        return MAV_RESULT_ACCEPTED;
    case MAV_CMD_REQUEST_MESSAGE: {
        float id = c->param1;
        if (id == (float)MAVLINK_MSG_ID_AUTOPILOT_VERSION) *then_version = true;
        else if (id == (float)MAVLINK_MSG_ID_HEARTBEAT) *then_telemetry = TEL_HEARTBEAT;
        else if (id == (float)MAVLINK_MSG_ID_BLIMP_STATE) *then_telemetry = TEL_STATE;
        else if (id == (float)MAVLINK_MSG_ID_ATTITUDE) *then_telemetry = TEL_ATTITUDE;
        else if (id == (float)MAVLINK_MSG_ID_DISTANCE_SENSOR) *then_telemetry = TEL_DISTANCE;
        else if (id == (float)MAVLINK_MSG_ID_SYS_STATUS) *then_telemetry = TEL_SYS;
        else {
            int r = gcs_command(c, L.now_us); /* PROTOCOL_VERSION, AVAILABLE_MODES, ... (gcs.c) */
            return r >= 0 ? (uint8_t)r : MAV_RESULT_DENIED; /* a message we do not send */
        }
        return MAV_RESULT_ACCEPTED;
    }
    default: {
        int r = gcs_command(c, L.now_us); /* standard modes (gcs.c) */
        return r >= 0 ? (uint8_t)r : MAV_RESULT_UNSUPPORTED;
    }
    }
}

static void handle_command(uint8_t port, const mavlink_message_t *msg)
{
    mavlink_command_long_t c;
    mavlink_msg_command_long_decode(msg, &c);
    if (!for_us(c.target_system, true) || (c.target_component != LINK_COMPID && c.target_component != 0u)) return;
    bool then_version = false;
    int then_telemetry = -1;
    uint8_t result = command_result(&c, &then_version, &then_telemetry);
    L.stats.commands++;
    link_activity(msg, c.target_system == L.sysid);
    send_ack(port, msg, c.command, result);
    gcs_after_ack(port);
    if (then_version) send_autopilot_version(port);
    if (then_telemetry >= 0) {
        send_telemetry(port, then_telemetry);
        if (then_telemetry == TEL_STATE) vehicle_reset_loop_time_max();
    }
}

static const char *set_refusal(param_set_result_t r)
{
    switch (r) {
    case PARAM_SET_NOT_FINITE: return " refused: NaN/Inf";
    case PARAM_SET_RANGE: return " refused: out of range";
    case PARAM_SET_NOT_INTEGER: return " refused: not an integer";
    default: return " refused";
    }
}

static void refill_replies(void)
{
    float dt_s = (float)(L.now_us - L.reply_refill_us) * 1e-6f;
    L.reply_refill_us = L.now_us;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        float t = L.reply_tokens[p] + dt_s * LINK_REPLY_RATE_HZ;
        L.reply_tokens[p] = t < LINK_REPLY_BURST ? t : LINK_REPLY_BURST;
    }
}

static bool take_reply(uint8_t port)
{
    if (L.reply_tokens[port] < 1.0f) return false;
    L.reply_tokens[port] -= 1.0f;
    return true;
}

static void handle_param(uint8_t port, const mavlink_message_t *msg)
{
    uint8_t target = 0;
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_PARAM_REQUEST_LIST: {
        mavlink_param_request_list_t r;
        mavlink_msg_param_request_list_decode(msg, &r);
        if (!for_us(r.target_system, true)) return;
        target = r.target_system;
        L.list[port] = (param_list_t){.active = true, .next = 0, .due_us = L.now_us};
        break;
    }
    case MAVLINK_MSG_ID_PARAM_REQUEST_READ: {
        mavlink_param_request_read_t r;
        mavlink_msg_param_request_read_decode(msg, &r);
        if (!for_us(r.target_system, true)) return;
        target = r.target_system;
        int id = r.param_index >= 0 ? (r.param_index < PARAM_COUNT ? r.param_index : -1) : param_find(r.param_id);
        if (id >= 0 && take_reply(port)) send_param_value(port, (param_id_t)id);
        break;
    }
    default: { /* PARAM_SET */
        mavlink_param_set_t s;
        mavlink_msg_param_set_decode(msg, &s);
        if (!for_us(s.target_system, true)) return;
        target = s.target_system;
        char name[17];
        memcpy(name, s.param_id, 16);
        name[16] = '\0';
        int id = param_find(name);
        char text[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
        if (id < 0) {
            L.stats.param_sets_refused++;
            text3(text, sizeof text, "PARAM_SET: no parameter ", name, "");
            if (take_reply(port)) send_statustext_port(port, MAV_SEVERITY_WARNING, text);
            break;
        }
        if (id == PARAM_SIG_RADIO_SETUP && !hal_serial_is_trusted(port)) {
            /* Unkeyed, anyone on the radio may set parameters: this one would let them key us. */
            L.stats.param_sets_refused++;
            if (take_reply(port)) {
                send_statustext_port(port, MAV_SEVERITY_WARNING, "SIG_RADIO_SETUP refused: set it over the wire");
                send_param_value(port, (param_id_t)id);
            }
            break;
        }
        param_set_result_t r = param_try_set((param_id_t)id, s.param_value);
        if (r == PARAM_SET_OK) {
            L.stats.param_sets_ok++;
            for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
                if (take_reply(p)) send_param_value(p, (param_id_t)id);
            }
        } else {
            L.stats.param_sets_refused++;
            text3(text, sizeof text, name, set_refusal(r), "");
            if (take_reply(port)) { /* the refusal, and the value in force, unchanged */
                send_statustext_port(port, MAV_SEVERITY_WARNING, text);
                send_param_value(port, (param_id_t)id);
            }
        }
        break;
    }
    }
    link_activity(msg, target == L.sysid);
}

static void handle(uint8_t port, const mavlink_message_t *msg, bool authenticated)
{
    if (msg->sysid == L.sysid) return; /* our own frames echoed, or a blimp with our id */
    if (msg->msgid == MAVLINK_MSG_ID_HEARTBEAT) {
        if (authenticated && mavlink_msg_heartbeat_get_type(msg) == MAV_TYPE_GCS) link_activity(msg, true);
        return;
    }
    if (msg->msgid == MAVLINK_MSG_ID_SETUP_SIGNING) {
        handle_setup_signing(port, msg, authenticated);
        return;
    }
    if (!authenticated) { /* only with a locked key store: nothing else passes the library */
        L.stats.rx_refused++;
        if (msg->msgid == MAVLINK_MSG_ID_BLIMP_SETPOINT && mavlink_msg_blimp_setpoint_get_target_system(msg) == L.sysid)
            commander_count_rejected_setpoint();
        return;
    }
    switch (msg->msgid) {
    case MAVLINK_MSG_ID_BLIMP_SETPOINT: handle_setpoint(msg); break;
    case MAVLINK_MSG_ID_COMMAND_LONG: handle_command(port, msg); break;
    case MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
    case MAVLINK_MSG_ID_PARAM_REQUEST_READ:
    case MAVLINK_MSG_ID_PARAM_SET: handle_param(port, msg); break;
    case MAVLINK_MSG_ID_BLIMP_SWARM_ROLE: link_activity(msg, role_lists_us(msg)); break;
    default: /* HIL inputs, a general ground station's (gcs.c), else not ours */
        if (!hil_handle_message(port, msg, L.now_us)) (void)gcs_handle_message(port, msg);
        break;
    }
}

/* A frame the library refused on signature grounds (keyed link). */
static void rejected(uint8_t port, const mavlink_message_t *msg, uint8_t signing_status)
{
    if (!(msg->incompat_flags & MAVLINK_IFLAG_SIGNED)) L.stats.rx_unsigned++;
    else if (signing_status == MAVLINK_SIGNING_STATUS_REPLAY || signing_status == MAVLINK_SIGNING_STATUS_OLD_TIMESTAMP)
        L.stats.rx_replay++;
    else L.stats.rx_bad_signature++;
    L.drop_window_bad++;
    if (msg->msgid == MAVLINK_MSG_ID_BLIMP_SETPOINT && mavlink_msg_blimp_setpoint_get_target_system(msg) == L.sysid)
        commander_count_rejected_setpoint();
    if (msg->msgid == MAVLINK_MSG_ID_SETUP_SIGNING && mavlink_msg_setup_signing_get_target_system(msg) == L.sysid) {
        L.stats.signing_refused++;
        refusal_text(port, "SETUP_SIGNING refused: sign with the current key");
    }
    if (msg->msgid == MAVLINK_MSG_ID_COMMAND_LONG && mavlink_msg_command_long_get_target_system(msg) == L.sysid)
        refusal_text(port, "command refused: sign it with the blimp's key");
}

/* The payload, and the signature but its last byte, of the frame being parsed, in one piece: what
 * the library's parser (mavlink_frame_char_buffer, states GOT_MSGID3 and SIGNATURE_WAIT*) does to
 * them byte by byte, the same stores, CRC and state, without a call per byte. The header, the CRC
 * and the last signature byte (which runs the check) go through the library. Returns the bytes
 * taken, 0 when the parser is in any other state. */
static size_t take_run(mavlink_message_t *rx, mavlink_status_t *st, const uint8_t *p, size_t n)
{
    size_t k;
    if (st->parse_state == MAVLINK_PARSE_STATE_GOT_MSGID3 && st->packet_idx < rx->len) {
        k = (size_t)(rx->len - st->packet_idx);
        if (k > n) k = n;
        uint8_t *dst = (uint8_t *)_MAV_PAYLOAD_NON_CONST(rx) + st->packet_idx;
        uint16_t crc = rx->checksum;
        for (size_t i = 0; i < k; i++) {
            dst[i] = p[i];
            crc = crc16_mcrf4xx_step(crc, p[i]);
        }
        rx->checksum = crc;
        st->packet_idx = (uint8_t)(st->packet_idx + k);
        if (st->packet_idx == rx->len) st->parse_state = MAVLINK_PARSE_STATE_GOT_PAYLOAD;
    } else if ((st->parse_state == MAVLINK_PARSE_STATE_SIGNATURE_WAIT ||
                st->parse_state == MAVLINK_PARSE_STATE_SIGNATURE_WAIT_BAD_CRC) &&
               st->signature_wait > 1u && st->signature_wait <= MAVLINK_SIGNATURE_BLOCK_LEN) {
        k = (size_t)st->signature_wait - 1u;
        if (k > n) k = n;
        memcpy(&rx->signature[MAVLINK_SIGNATURE_BLOCK_LEN - st->signature_wait], p, k);
        st->signature_wait = (uint8_t)(st->signature_wait - k);
    } else {
        return 0;
    }
    st->msg_received = MAVLINK_FRAMING_INCOMPLETE;
    return k;
}

static void receive(uint8_t port)
{
    uint8_t buf[64];
    uint8_t chan = link_chan(port);
    /* the frame being handled: the library's parse buffer itself (no copy of it per frame) */
    mavlink_message_t *rx = mavlink_get_channel_buffer(chan);
    size_t budget = LINK_RX_BUDGET;
    L.signing.last_status = MAVLINK_SIGNING_STATUS_NONE;
    while (budget > 0) {
        size_t n = hal_serial_read(port, buf, budget < sizeof buf ? budget : sizeof buf);
        if (n == 0) break;
        budget -= n;
        mavlink_status_t *st = mavlink_get_channel_status(chan);
        for (size_t k = 0; k < n;) {
            size_t run = take_run(rx, st, buf + k, n - k);
            if (run) {
                k += run;
                continue;
            }
            uint8_t r = mavlink_frame_char_buffer(rx, st, buf[k++], NULL, NULL);
            if (r == MAVLINK_FRAMING_INCOMPLETE) continue;
            uint8_t sig = (uint8_t)L.signing.last_status; /* set by the library's check of this frame */
            L.signing.last_status = MAVLINK_SIGNING_STATUS_NONE; /* (only that check writes it) */
            if (r == MAVLINK_FRAMING_BAD_CRC) {
                L.stats.rx_bad_crc++;
                L.drop_window_bad++;
                continue;
            }
            L.heard[port] = true;
            L.heard_us[port] = L.now_us;
            if (r == MAVLINK_FRAMING_BAD_SIGNATURE) {
                rejected(port, rx, sig);
                continue;
            }
            bool verified = L.keyed && (rx->incompat_flags & MAVLINK_IFLAG_SIGNED) && sig == MAVLINK_SIGNING_STATUS_OK;
            if (verified && frame_timestamp(rx) <= L.ts_floor) {
                /* Signed before our last boot: a replay the library's fresh stream table cannot see. */
                rejected(port, rx, MAVLINK_SIGNING_STATUS_REPLAY);
                continue;
            }
            L.stats.rx_packets++;
            L.drop_window_rx++;
            handle(port, rx, !L.keyed || (verified && !L.locked));
        }
    }
}

/* ---- periodic work ---- */

/* [us] of a TEL_*_HZ rate; 0 turns the stream off. A rate near 0 Hz (TEL_*_HZ accepts any value in
 * [0, max], 1e-45 too) saturates at about 66 minutes instead of overflowing the conversion. */
static uint32_t period_from_hz(float hz)
{
    if (!(hz > 0.0f)) return 0u;
    float us = 1.0e6f / hz + 0.5f;
    return us < 4.0e9f ? (uint32_t)us : 4000000000u;
}

static void read_params(void)
{
    static const param_id_t rate_ids[TEL_COUNT] = {PARAM_COUNT, PARAM_TEL_STATE_HZ, PARAM_TEL_ATT_HZ,
                                                   PARAM_TEL_DIST_HZ, PARAM_TEL_SYS_HZ};
    L.period_us[TEL_HEARTBEAT] = LINK_HEARTBEAT_PERIOD_US;
    for (int k = 1; k < TEL_COUNT; k++) {
        uint32_t p = period_from_hz(param_get(rate_ids[k]));
        if (p && !L.period_us[k]) L.due_us[k] = L.now_us; /* just enabled: start now */
        L.period_us[k] = p;
    }
    int lo = param_find("ALT_RNG_MIN"), hi = param_find("ALT_RNG_MAX");
    L.range_min_m = lo >= 0 ? param_get((param_id_t)lo) : LINK_ZERO_RANGE_MIN_M;
    L.range_max_m = hi >= 0 ? param_get((param_id_t)hi) : LINK_ZERO_RANGE_MAX_M;
}

/* Heartbeats go out on every port; the telemetry streams on the radio, and on another port while
 * someone there talks to us. */
static bool streams_to(uint8_t port, int what)
{
    if (what == TEL_HEARTBEAT || port == HAL_SERIAL_RADIO) return true;
    return L.heard[port] && (int64_t)(L.now_us - L.heard_us[port]) < (int64_t)LINK_PORT_IDLE_US;
}

static void send_due_telemetry(void)
{
    for (int k = 0; k < TEL_COUNT; k++) {
        if (!L.period_us[k] || (int64_t)(L.now_us - L.due_us[k]) < 0) continue;
        for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
            if (streams_to(p, k)) send_telemetry(p, k);
            if (k == TEL_HEARTBEAT && streams_to(p, TEL_SYS)) gcs_heartbeat_extras(p, L.now_us); /* same frame */
        }
        if (k == TEL_STATE) vehicle_reset_loop_time_max();
        L.due_us[k] += L.period_us[k];
        if ((int64_t)(L.now_us - L.due_us[k]) >= 0) L.due_us[k] = L.now_us + L.period_us[k]; /* fell behind */
    }
}

static void send_param_lists(void)
{
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        param_list_t *l = &L.list[p];
        if (!l->active || (int64_t)(L.now_us - l->due_us) < 0) continue;
        send_param_value(p, (param_id_t)l->next);
        l->next++;
        l->due_us = L.now_us + LINK_PARAM_PERIOD_US;
        if (l->next >= PARAM_COUNT) l->active = false;
    }
}

static void save_params_when_settled(void)
{
    if (params_generation() != L.params_gen) {
        L.params_gen = params_generation();
        L.params_dirty = true;
        L.params_changed_us = L.now_us;
        read_params();
    }
    if (!L.params_dirty || (int64_t)(L.now_us - L.params_changed_us) < (int64_t)LINK_PARAM_SAVE_DELAY_US ||
        (int64_t)(L.now_us - L.params_retry_us) < 0)
        return;
    if (params_save()) {
        L.params_dirty = false;
        L.stats.params_saved++;
    } else {
        L.params_retry_us = L.now_us + LINK_SAVE_RETRY_US;
        link_statustext(MAV_SEVERITY_ERROR, "params: save to storage failed");
    }
}

static void reboot_when_due(void)
{
    if (!L.reboot_pending || (int64_t)(L.now_us - L.reboot_at_us) < 0) return;
    L.reboot_pending = false;
    if (L.params_dirty && params_save()) L.params_dirty = false;
    if (L.keyed && !L.locked) (void)save_signing(); /* exact timestamp: no replay window after this boot */
    hal_system_reboot();
}

/* ---- entry points ---- */

static const char *params_load_text(params_load_t r)
{
    switch (r) {
    case PARAMS_LOAD_CORRUPT: return "params: stored block corrupt, defaults restored";
    case PARAMS_LOAD_MISMATCH: return "params: stored table differs, defaults restored";
    case PARAMS_LOAD_PARTIAL: return "params: stored values out of range, defaulted";
    default: return NULL;
    }
}

void link_init(uint64_t now_us)
{
    memset(&L, 0, sizeof L);
    L.now_us = now_us;
    L.reply_refill_us = now_us;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) L.reply_tokens[p] = LINK_REPLY_BURST;
    L.sysid = (uint8_t)param_get_i(PARAM_SYSID);
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        memset(mavlink_get_channel_status(link_chan(p)), 0, sizeof(mavlink_status_t));
        memset(mavlink_get_channel_buffer(link_chan(p)), 0, sizeof(mavlink_message_t));
    }
    load_signing();
    for (int k = 0; k < TEL_COUNT; k++) L.due_us[k] = now_us;
    read_params();
    L.params_gen = params_generation();
    L.ready = true;
    const char *text = params_load_text(params_load_result());
    if (text) link_statustext(MAV_SEVERITY_WARNING, text);
    if (L.locked) link_statustext(MAV_SEVERITY_CRITICAL, "signing: key store corrupt, set key over the wire");
}

void link_update(uint64_t now_us)
{
    if (!L.ready) return;
    L.now_us = now_us;
    signing_tick();
    refill_replies();
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) receive(p);
    signing_tick();
    save_params_when_settled();
    send_due_telemetry();
    send_param_lists();
    reboot_when_due();
}

const link_stats_t *link_stats(void) { return &L.stats; }
uint8_t link_sysid(void) { return L.sysid; }

void link_send(uint8_t port, mavlink_message_t *msg)
{
    const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msg->msgid);
    if (!L.ready || !e || port >= HAL_SERIAL_PORTS || msg->len > e->max_msg_len) return;
    /* beyond len the payload was zeros (trimmed), where packing then wrote its CRC: zeros again */
    memset(_MAV_PAYLOAD_NON_CONST(msg) + msg->len, 0, (size_t)(e->max_msg_len - msg->len));
    prepare_chan(port);
    mavlink_finalize_message_chan(msg, L.sysid, LINK_COMPID, link_chan(port), e->min_msg_len, e->max_msg_len,
                                  e->crc_extra);
    write_frame(port, msg);
}
bool link_signing_active(void) { return L.keyed; }
uint64_t link_signing_timestamp(void) { return L.signing.timestamp; }

/* Read here: the library's channel status array is static to this translation unit. */
bool link_parser_between_frames(const mavlink_status_t *status)
{
    return status->parse_state == MAVLINK_PARSE_STATE_IDLE || status->parse_state == MAVLINK_PARSE_STATE_UNINIT;
}

bool link_rx_idle(uint8_t port)
{
    if (port >= HAL_SERIAL_PORTS) return false;
    return link_parser_between_frames(mavlink_get_channel_status(link_chan(port)));
}
