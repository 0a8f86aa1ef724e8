/* libFuzzer harnesses (b) link_frames and (c) link_keyed (built with -DFUZZ_KEYED=1), structure-aware
 * (docs/fuzzing.md; issue 10; DESIGN.md contract 6). An input is a list of records, each a control
 * byte and one MAVLink 2 frame; the custom mutator changes message ids, fields and payloads of our
 * dialect and common.xml and re-finalises every frame with the generated library's own
 * mavlink_finalize_message_buffer, so the CRC stays valid and inputs reach the dispatch, the
 * parameter protocol, COMMAND_LONG and SETUP_SIGNING. The harness plays the ground station: it signs
 * records (with the library) as the control byte says: with the blimp's key, another key, or a
 * replayed timestamp. On a keyed link no record without a fresh valid signature may change a
 * parameter, arm, be obeyed as a command/setpoint/PARAM_SET, or change the key (save a SETUP_SIGNING
 * over the trusted wired port). */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "boards/host/host_board.h"
#include "fw_harness.h"
#include "modules/link.h"
#include "modules/params.h"
#include "modules/vehicle.h"

#define MAVLINK_USE_MESSAGE_INFO
#include <blimp/mavlink.h>

#ifndef FUZZ_KEYED
#define FUZZ_KEYED 0
#endif

size_t LLVMFuzzerMutate(uint8_t *data, size_t size, size_t max_size);

/* ---- the input: records ---------------------------------------------------------------------
 * record = ctl, frame (0xFD, len, incompat, compat, seq, sysid, compid, msgid[3], payload[len],
 *          crc[2], and 13 signature bytes when incompat says signed)
 * ctl bit 0: port (0 radio, 1 wired); bits 1-2: how the harness sends it (SEND_*); bits 3-5: extra
 * main-loop iterations after it; bits 6-7: then a jump of the clock (JUMP_US). A record with neither
 * shares its main-loop iteration with the records that follow it (see run). */
enum { SEND_AS_IS = 0, SEND_SIGNED = 1, SEND_WRONG_KEY = 2, SEND_REPLAY = 3 };
static const uint64_t JUMP_US[4] = {0u, 300000u, 1500000u, 6000000u};
#define MAX_RECORDS 24
#define HEADER_LEN 10u  /* magic .. msgid */
#define SIGNATURE_LEN 13u

typedef struct {
    uint8_t ctl;
    mavlink_message_t msg;
} record_t;

static size_t frame_size(const uint8_t *f, size_t avail)
{
    if (avail < HEADER_LEN + 2u || f[0] != MAVLINK_STX) return 0;
    size_t n = HEADER_LEN + f[1] + 2u + ((f[2] & MAVLINK_IFLAG_SIGNED) ? SIGNATURE_LEN : 0u);
    return n <= avail ? n : 0;
}

/* Split data into records (stops at the first that is not one). Returns the count; offsets and
 * sizes of each frame in *at / *len when given. */
static int parse_records(const uint8_t *data, size_t size, record_t *out, size_t *at, size_t *len)
{
    int n = 0;
    size_t i = 0;
    while (n < MAX_RECORDS && i + 1 < size) {
        size_t fs = frame_size(data + i + 1, size - i - 1);
        if (!fs) break;
        if (out) {
            const uint8_t *f = data + i + 1;
            record_t *r = &out[n];
            memset(r, 0, sizeof *r);
            r->ctl = data[i];
            r->msg.magic = f[0];
            r->msg.len = f[1];
            r->msg.incompat_flags = f[2];
            r->msg.compat_flags = f[3];
            r->msg.seq = f[4];
            r->msg.sysid = f[5];
            r->msg.compid = f[6];
            r->msg.msgid = (uint32_t)f[7] | ((uint32_t)f[8] << 8) | ((uint32_t)f[9] << 16);
            memcpy(_MAV_PAYLOAD_NON_CONST(&r->msg), f + HEADER_LEN, f[1]);
        }
        if (at) at[n] = i + 1;
        if (len) len[n] = fs;
        n++;
        i += 1 + fs;
    }
    return n;
}

/* Re-finalise a frame with the library (CRC over header and payload with the message's CRC extra;
 * signed when signing is given) and serialise it after its control byte. */
static size_t finalize_record(record_t *r, mavlink_signing_t *signing, uint8_t *out, size_t cap)
{
    const mavlink_msg_entry_t *e = mavlink_get_msg_entry(r->msg.msgid);
    mavlink_status_t st;
    memset(&st, 0, sizeof st);
    st.current_tx_seq = r->msg.seq;
    st.signing = signing;
    uint8_t len = r->msg.len;
    uint8_t min_len = e ? e->min_msg_len : len;
    if (e && len < e->max_msg_len) { /* the library's truncation is undone by zero padding */
        memset(_MAV_PAYLOAD_NON_CONST(&r->msg) + len, 0, (size_t)(e->max_msg_len - len));
        len = e->max_msg_len;
    }
    mavlink_finalize_message_buffer(&r->msg, r->msg.sysid, r->msg.compid, &st, min_len, len,
                                    e ? e->crc_extra : 0u);
    uint8_t frame[MAVLINK_MAX_PACKET_LEN];
    uint16_t n = mavlink_msg_to_send_buffer(frame, &r->msg);
    if ((size_t)n + 1u > cap) return 0;
    out[0] = r->ctl;
    memcpy(out + 1, frame, n);
    return (size_t)n + 1u;
}

/* ---- the ground station ------------------------------------------------------------------- */

#define TS_2026 (12ull * 365u * 24u * 3600u * 100000u) /* [10 us] since 2015-01-01 */
static const uint8_t KEY[32] = {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15, 16,
                                17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32};
/* Offsets in the signing slot (signing_block_t of firmware/modules/link.c): magic u32, version u16,
 * keyed u16, key[32], timestamp, CRC. */
#define SLOT_KEYED 6u
#define SLOT_KEY 8u
#define SLOT_IDENTITY_LEN 40u /* magic, version, keyed, key: what a refused frame must not change */

typedef struct {
    uint8_t sysid, compid, link_id;
    uint64_t ts;
} stream_t;

static struct {
    uint64_t ts;              /* last timestamp the ground station signed with */
    stream_t streams[64];     /* what it signed, per stream, since the blimp's last SETUP_SIGNING */
    int n_streams;
    uint32_t signing_setups;
    bool dirty[HAL_SERIAL_PORTS]; /* a frame sent as is since the parser was last made idle */
} G;

static void read_slot(uint8_t out[SLOT_IDENTITY_LEN])
{
    memset(out, 0, SLOT_IDENTITY_LEN);
    (void)host_storage_raw(HAL_STORAGE_SIGNING, out, SLOT_IDENTITY_LEN);
}

static stream_t *stream_of(const mavlink_message_t *m, uint8_t link_id, bool add)
{
    for (int k = 0; k < G.n_streams; k++) {
        stream_t *s = &G.streams[k];
        if (s->sysid == m->sysid && s->compid == m->compid && s->link_id == link_id) return s;
    }
    /* the blimp keeps MAVLINK_MAX_SIGNING_STREAMS = 32 (link.c) and refuses new ones after that */
    if (!add || G.n_streams == 32 || !mavlink_get_msg_entry(m->msgid)) return NULL;
    stream_t *s = &G.streams[G.n_streams++];
    *s = (stream_t){m->sysid, m->compid, link_id, 0};
    return s;
}

/* Sign r as `how` says and inject it; returns false when it cannot be sent as asked (a replay of a
 * stream whose timestamp we do not know and cannot make too old). */
static bool send_record(record_t *r, uint8_t port, int how, const uint8_t *frame, size_t frame_len)
{
    if (how == SEND_AS_IS) {
        fuzz_inject(port, frame, frame_len);
        G.dirty[port] = true; /* unknown incompat flags make the parser drop it and resync inside it */
        return true;
    }
    uint8_t slot[SLOT_IDENTITY_LEN];
    read_slot(slot);
    mavlink_signing_t s;
    memset(&s, 0, sizeof s);
    s.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
    s.link_id = port;
    memcpy(s.secret_key, slot + SLOT_KEY, sizeof s.secret_key);
    uint64_t now = link_signing_timestamp();
    if (how == SEND_WRONG_KEY) {
        s.secret_key[r->msg.seq & 31u] ^= (uint8_t)(1u << (r->msg.sysid & 7u));
        s.timestamp = (G.ts > now ? G.ts : now) + 1u;
    } else if (how == SEND_SIGNED) {
        s.timestamp = (G.ts > now ? G.ts : now) + 1u;
        G.ts = s.timestamp;
        stream_t *st = stream_of(&r->msg, port, true);
        if (st) st->ts = s.timestamp;
    } else { /* replay: the last timestamp of this stream, or one older than the library's minute */
        stream_t *st = stream_of(&r->msg, port, false);
        if (st) s.timestamp = st->ts;
        else if (now > 2u * 6000000u) s.timestamp = now - 6000000u - 1000u;
        else return false;
    }
    uint8_t buf[MAVLINK_MAX_PACKET_LEN + 1];
    size_t n = finalize_record(r, &s, buf, sizeof buf);
    fuzz_inject(port, buf + 1, n - 1);
    return true;
}

/* ---- the keyed-link property ---------------------------------------------------------------- */

typedef struct {
    float params[PARAM_COUNT];
    bool armed;
    link_stats_t stats;
    uint8_t slot[SLOT_IDENTITY_LEN];
} snapshot_t;

static void snap(snapshot_t *s)
{
    for (int id = 0; id < PARAM_COUNT; id++) s->params[id] = param_get((param_id_t)id);
    s->armed = vehicle_status()->armed;
    s->stats = *link_stats();
    read_slot(s->slot);
}

static void check_refused(const snapshot_t *b, const record_t *r, uint8_t port)
{
    snapshot_t a;
    snap(&a);
    for (int id = 0; id < PARAM_COUNT; id++) {
        if (memcmp(&a.params[id], &b->params[id], sizeof(float)) != 0)
            fuzz_fail("keyed link: a frame without a valid signature (msgid %u, port %u) changed %s from %g to %g",
                      (unsigned)r->msg.msgid, port, param_def((param_id_t)id)->name, (double)b->params[id],
                      (double)a.params[id]);
    }
    if (!b->armed && a.armed) fuzz_fail("keyed link: a frame without a valid signature armed the blimp");
    if (b->armed && !a.armed && !(vehicle_status()->failsafe & BLIMP_FAILSAFE_LINK_LOST))
        fuzz_fail("keyed link: a frame without a valid signature disarmed the blimp");
    if (a.stats.commands != b->stats.commands || a.stats.setpoints != b->stats.setpoints ||
        a.stats.param_sets_ok != b->stats.param_sets_ok)
        fuzz_fail("keyed link: a frame without a valid signature (msgid %u) was obeyed", (unsigned)r->msg.msgid);
    bool wired_setup = port == HAL_SERIAL_WIRED && r->msg.msgid == MAVLINK_MSG_ID_SETUP_SIGNING;
    if (!wired_setup && (memcmp(a.slot, b->slot, sizeof a.slot) != 0 || !link_signing_active() ||
                         a.stats.signing_setups != b->stats.signing_setups))
        fuzz_fail("keyed link: a frame without a valid signature (msgid %u, port %u) changed the key",
                  (unsigned)r->msg.msgid, port);
}

/* ---- the harness ---------------------------------------------------------------------------- */

/* Totals over a run, printed at exit when FUZZ_STATS is set (fuzz/run.py reads them). */
static struct {
    unsigned long long records, by_how[4], checked, keyed_checked_setup;
} S;

static void print_stats(void)
{
    fprintf(stderr,
            "==fuzz stats== records %llu: as is %llu, signed %llu, wrong key %llu, replayed %llu; "
            "refusals checked on a keyed link %llu (SETUP_SIGNING %llu)\n",
            S.records, S.by_how[SEND_AS_IS], S.by_how[SEND_SIGNED], S.by_how[SEND_WRONG_KEY],
            S.by_how[SEND_REPLAY], S.checked, S.keyed_checked_setup);
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    if (getenv("FUZZ_STATS")) atexit(print_stats);
    return 0;
}

static void boot(void)
{
    fuzz_boot();
    memset(&G, 0, sizeof G);
    G.ts = TS_2026 + 1000u;
    fuzz_step(FUZZ_DT_US);
#if FUZZ_KEYED
    /* the operator sets the swarm key over the trusted wire, as blimp-gs keys does */
    record_t r;
    memset(&r, 0, sizeof r);
    mavlink_setup_signing_t s = {.initial_timestamp = TS_2026, .target_system = 1, .target_component = 1};
    memcpy(s.secret_key, KEY, sizeof KEY);
    mavlink_msg_setup_signing_encode(255, 190, &r.msg, &s);
    r.msg.seq = 0; /* not the library's channel counter, which goes on from boot to boot */
    uint8_t buf[MAVLINK_MAX_PACKET_LEN + 1];
    size_t n = finalize_record(&r, NULL, buf, sizeof buf);
    fuzz_inject(HAL_SERIAL_WIRED, buf + 1, n - 1);
    fuzz_step(FUZZ_DT_US);
    if (!link_signing_active()) fuzz_fail("harness: the wired SETUP_SIGNING did not key the link");
#else
    (void)KEY;
#endif
    G.signing_setups = link_stats()->signing_setups;
}

/* Records are handled in batches, one main-loop iteration each, as a burst of frames arrives. A
 * record ends its batch (the iteration runs after it) when it asks for time (extra iterations, a
 * clock jump), when it is checked on its own (a refusal on a keyed link: the snapshot before it, the
 * check after), or when the harness must see its effect before it makes the next record (a
 * SETUP_SIGNING: the key and whether the link is keyed; nothing else changes them). The batch ends
 * before a record that would not fit one iteration's receive budget, and before a record not sent as
 * is on a port that one sent as is has left unread: the firmware's parser is asked whether that left
 * a frame open (fuzz_close_frames), about bytes it has read. */
static void run(const uint8_t *data, size_t size)
{
    static record_t recs[MAX_RECORDS];
    size_t at[MAX_RECORDS], len[MAX_RECORDS];
    int n = parse_records(data, size, recs, at, len);
    for (int k = 0; k < n; k++) {
        record_t *r = &recs[k];
        uint8_t port = r->ctl & 1u;
        int how = (r->ctl >> 1) & 3;
        unsigned extra = (r->ctl >> 3) & 7u;
        uint64_t jump = JUMP_US[r->ctl >> 6];
        if (how != SEND_AS_IS && G.dirty[port]) { /* end any frame left open: this one is parsed whole */
            fuzz_close_frames(1u << port);
            G.dirty[port] = false;
        }
        bool alone = link_signing_active() && how != SEND_SIGNED;
        bool pending = fuzz_pending(0) + fuzz_pending(1) > 0;
        if (pending && (alone || fuzz_pending(port) + MAVLINK_MAX_PACKET_LEN > FUZZ_RX_BUDGET))
            fuzz_step(FUZZ_DT_US);
        snapshot_t before;
        if (alone) snap(&before);
        bool sent = send_record(r, port, how, data + at[k], len[k]);
        S.records++;
        S.by_how[how]++;
        if (!(alone || extra || jump || r->msg.msgid == MAVLINK_MSG_ID_SETUP_SIGNING)) continue;
        fuzz_step(FUZZ_DT_US); /* one iteration takes the batch (within the budget) */
        if (alone && sent) {
            check_refused(&before, r, port);
            S.checked++;
            if (r->msg.msgid == MAVLINK_MSG_ID_SETUP_SIGNING) S.keyed_checked_setup++;
        }
        for (unsigned e = extra; e > 0; e--) fuzz_step(FUZZ_DT_US);
        if (jump) fuzz_step(jump);
        if (link_stats()->signing_setups != G.signing_setups) { /* a new key: new streams */
            G.signing_setups = link_stats()->signing_setups;
            G.n_streams = 0;
        }
    }
    if (fuzz_pending(0) + fuzz_pending(1) > 0) fuzz_step(FUZZ_DT_US); /* the last batch */
    fuzz_step(2000000u); /* the parameter save and the timeouts are due */
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const fuzz_harness_t harness = {boot, run, &G, sizeof G};
    if (parse_records(data, size, NULL, NULL, NULL) == 0) return -1;
    return fuzz_execute(&harness, data, size);
}

/* ---- the mutator ---------------------------------------------------------------------------- */

static uint32_t rng_state;
static uint32_t rnd(uint32_t n) /* xorshift32, in [0, n) */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return n ? rng_state % n : 0u;
}

/* What the link handles, what it must ignore, and what a board in HIL mode takes. */
static const uint32_t MSGIDS[] = {
    MAVLINK_MSG_ID_HEARTBEAT,         MAVLINK_MSG_ID_BLIMP_SETPOINT,     MAVLINK_MSG_ID_BLIMP_SETPOINT,
    MAVLINK_MSG_ID_BLIMP_SWARM_ROLE,  MAVLINK_MSG_ID_BLIMP_STATE,        MAVLINK_MSG_ID_COMMAND_LONG,
    MAVLINK_MSG_ID_COMMAND_LONG,      MAVLINK_MSG_ID_COMMAND_INT,        MAVLINK_MSG_ID_PARAM_SET,
    MAVLINK_MSG_ID_PARAM_SET,         MAVLINK_MSG_ID_PARAM_REQUEST_READ, MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    MAVLINK_MSG_ID_SETUP_SIGNING,     MAVLINK_MSG_ID_SETUP_SIGNING,      MAVLINK_MSG_ID_HIL_SENSOR,
    MAVLINK_MSG_ID_DISTANCE_SENSOR,   MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, MAVLINK_MSG_ID_TIMESYNC,
    MAVLINK_MSG_ID_STATUSTEXT,        MAVLINK_MSG_ID_PARAM_VALUE,        MAVLINK_MSG_ID_COMMAND_ACK,
};
static const uint16_t COMMANDS[] = {
    MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, MAV_CMD_PREFLIGHT_CALIBRATION,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_CMD_DO_SET_MODE, 0u, 65535u,
};
static const float FLOATS[] = {
    0.0f, -0.0f, 1.0f, -1.0f, 0.5f, 2.0f, 1.5f, 0.1f, 100.0f, 148.0f, 42601.0f, 21196.0f, 1e9f, -1e9f,
    3.4e38f, -3.4e38f, 1e-45f, -1e-45f, 1.17549435e-38f, 16777217.0f, INFINITY, -INFINITY, NAN, -NAN,
};

static const mavlink_message_info_t *info_of(uint32_t msgid) { return mavlink_get_message_info_by_id(msgid); }

static unsigned type_size(mavlink_message_type_t t)
{
    switch (t) {
    case MAVLINK_TYPE_CHAR: case MAVLINK_TYPE_UINT8_T: case MAVLINK_TYPE_INT8_T: return 1;
    case MAVLINK_TYPE_UINT16_T: case MAVLINK_TYPE_INT16_T: return 2;
    case MAVLINK_TYPE_UINT32_T: case MAVLINK_TYPE_INT32_T: case MAVLINK_TYPE_FLOAT: return 4;
    default: return 8;
    }
}

/* Give the payload its full length (zeros after what was sent, as the receiver reads it). */
static uint8_t *full_payload(record_t *r, uint8_t *len_out)
{
    const mavlink_msg_entry_t *e = mavlink_get_msg_entry(r->msg.msgid);
    uint8_t *p = (uint8_t *)_MAV_PAYLOAD_NON_CONST(&r->msg);
    if (e && r->msg.len < e->max_msg_len) {
        memset(p + r->msg.len, 0, (size_t)(e->max_msg_len - r->msg.len));
        r->msg.len = e->max_msg_len;
    }
    *len_out = r->msg.len;
    return p;
}

static void set_field(record_t *r)
{
    const mavlink_message_info_t *mi = info_of(r->msg.msgid);
    if (!mi || mi->num_fields == 0) return;
    const mavlink_field_info_t *f = &mi->fields[rnd(mi->num_fields)];
    uint8_t len;
    uint8_t *p = full_payload(r, &len);
    unsigned count = f->array_length ? f->array_length : 1u, size = type_size(f->type);
    unsigned idx = rnd(count);
    if (f->wire_offset + (idx + 1u) * size > len) return;
    uint8_t *at = p + f->wire_offset + idx * size;
    if (f->type == MAVLINK_TYPE_CHAR && f->array_length) { /* a name: a parameter's, or hostile */
        uint8_t name[16];
        unsigned n = f->array_length < 16u ? f->array_length : 16u;
        memset(name, 0, sizeof name);
        uint32_t how = rnd(4);
        if (how <= 1) {
            const param_def_t *d = param_def((param_id_t)rnd(PARAM_COUNT));
            memcpy(name, d->name, strlen(d->name) < n ? strlen(d->name) : n);
        } else if (how == 2) {
            for (unsigned k = 0; k < n; k++) name[k] = (uint8_t)('A' + rnd(26));
        } else {
            for (unsigned k = 0; k < n; k++) name[k] = (uint8_t)rnd(256);
        }
        memcpy(p + f->wire_offset, name, n);
        return;
    }
    if (strcmp(f->name, "target_system") == 0 || strcmp(f->name, "target_component") == 0) {
        static const uint8_t targets[] = {1, 1, 1, 0, 2, 255};
        *at = targets[rnd(sizeof targets)];
        return;
    }
    if (strcmp(f->name, "command") == 0 && size == 2) {
        uint16_t c = COMMANDS[rnd(sizeof COMMANDS / sizeof COMMANDS[0])];
        memcpy(at, &c, 2);
        return;
    }
    if (f->type == MAVLINK_TYPE_FLOAT) {
        float v = rnd(4) ? FLOATS[rnd(sizeof FLOATS / sizeof FLOATS[0])] : ((float)rnd(2001) - 1000.0f) / 100.0f;
        memcpy(at, &v, 4);
        return;
    }
    if (f->type == MAVLINK_TYPE_DOUBLE) {
        double v = (double)FLOATS[rnd(sizeof FLOATS / sizeof FLOATS[0])];
        memcpy(at, &v, 8);
        return;
    }
    static const uint64_t ints[] = {0u, 1u, 2u, 0x7Fu, 0x80u, 0xFFu, 0x7FFFu, 0x8000u, 0xFFFFu,
                                    0x7FFFFFFFu, 0x80000000u, 0xFFFFFFFFu, ~0ull, TS_2026, 1ull << 47};
    uint64_t v = rnd(3) ? ints[rnd(sizeof ints / sizeof ints[0])] : (uint64_t)rnd(0xFFFFFFFFu);
    memcpy(at, &v, size); /* little-endian host, as the wire */
}

static void new_record(record_t *r)
{
    memset(r, 0, sizeof *r);
    r->ctl = (uint8_t)(rnd(2) | (FUZZ_KEYED ? (1u << 1) : 0u));
    r->msg.sysid = 255;
    r->msg.compid = 190;
    r->msg.msgid = MSGIDS[rnd(sizeof MSGIDS / sizeof MSGIDS[0])];
    uint8_t len;
    (void)full_payload(r, &len);
    const mavlink_message_info_t *mi = info_of(r->msg.msgid);
    for (unsigned k = 0; mi && k < mi->num_fields; k++) { /* aim it at us */
        if (strcmp(mi->fields[k].name, "target_system") == 0 && mi->fields[k].wire_offset < len)
            ((uint8_t *)_MAV_PAYLOAD_NON_CONST(&r->msg))[mi->fields[k].wire_offset] = 1;
    }
}

static void mutate_record(record_t *recs, int *n)
{
    if (*n == 0) {
        new_record(&recs[0]);
        *n = 1;
        return;
    }
    record_t *r = &recs[rnd((uint32_t)*n)];
    switch (rnd(12)) {
    case 0: case 1: case 2: case 3: set_field(r); break;
    case 4: { /* payload bytes, by libFuzzer's own mutations (with its dictionary and CMP traces) */
        uint8_t len;
        uint8_t *p = full_payload(r, &len);
        size_t m = LLVMFuzzerMutate(p, len, MAVLINK_MAX_PAYLOAD_LEN);
        r->msg.len = (uint8_t)(m ? m : 1u);
        break;
    }
    case 5: { /* another message id; the payload stays as far as it goes */
        uint32_t id = rnd(8) ? MSGIDS[rnd(sizeof MSGIDS / sizeof MSGIDS[0])] : rnd(65536);
        r->msg.msgid = id;
        break;
    }
    case 6: r->ctl ^= (uint8_t)(1u << rnd(8)); break;
    case 7: { /* the sender */
        static const uint8_t ids[] = {255, 255, 1, 0, 2, 254};
        if (rnd(2)) r->msg.sysid = rnd(4) ? ids[rnd(sizeof ids)] : (uint8_t)rnd(256);
        else r->msg.compid = rnd(2) ? 190u : (uint8_t)rnd(256);
        break;
    }
    case 8: /* one more: a copy, or a new one */
        if (*n < MAX_RECORDS) {
            int at = (int)rnd((uint32_t)*n + 1u);
            memmove(&recs[at + 1], &recs[at], (size_t)(*n - at) * sizeof *recs);
            if (rnd(2)) recs[at] = recs[rnd((uint32_t)*n + 1u)];
            else new_record(&recs[at]);
            (*n)++;
        }
        break;
    case 9: /* one less */
        if (*n > 1) {
            int at = (int)rnd((uint32_t)*n);
            memmove(&recs[at], &recs[at + 1], (size_t)(*n - at - 1) * sizeof *recs);
            (*n)--;
        }
        break;
    case 10: { /* two swapped */
        record_t t = *r, *o = &recs[rnd((uint32_t)*n)];
        *r = *o;
        *o = t;
        break;
    }
    default: r->msg.seq = (uint8_t)rnd(256); break;
    }
}

static size_t serialise(record_t *recs, int n, uint8_t *data, size_t max_size)
{
    size_t out = 0;
    for (int k = 0; k < n; k++) {
        uint8_t buf[MAVLINK_MAX_PACKET_LEN + 1];
        size_t m = finalize_record(&recs[k], NULL, buf, sizeof buf);
        if (!m || out + m > max_size) break;
        memcpy(data + out, buf, m);
        out += m;
    }
    return out;
}

size_t LLVMFuzzerCustomMutator(uint8_t *data, size_t size, size_t max_size, unsigned int seed)
{
    static record_t recs[MAX_RECORDS + 1];
    rng_state = seed ? seed : 0x9E3779B9u;
    int n = parse_records(data, size, recs, NULL, NULL);
    for (uint32_t k = 1u + rnd(3); k > 0; k--) mutate_record(recs, &n);
    size_t out = serialise(recs, n, data, max_size);
    if (out == 0) { /* nothing fitted: one fresh record */
        new_record(&recs[0]);
        out = serialise(recs, 1, data, max_size);
    }
    return out;
}

size_t LLVMFuzzerCustomCrossOver(const uint8_t *d1, size_t s1, const uint8_t *d2, size_t s2, uint8_t *out,
                                 size_t max_out, unsigned int seed)
{
    static record_t a[MAX_RECORDS], b[MAX_RECORDS], c[MAX_RECORDS];
    rng_state = seed ? seed : 0x85EBCA6Bu;
    int na = parse_records(d1, s1, a, NULL, NULL), nb = parse_records(d2, s2, b, NULL, NULL);
    int ka = (int)rnd((uint32_t)na + 1u), kb = (int)rnd((uint32_t)nb + 1u), n = 0;
    for (int k = 0; k < ka && n < MAX_RECORDS; k++) c[n++] = a[k];   /* a's head ... */
    for (int k = kb; k < nb && n < MAX_RECORDS; k++) c[n++] = b[k];  /* ... b's tail */
    return serialise(c, n, out, max_out);
}
