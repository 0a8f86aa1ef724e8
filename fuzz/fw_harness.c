/* The firmware under fuzzing, its reset, and the properties checked after every main-loop iteration
 * (see fw_harness.h; docs/fuzzing.md). The firmware is the real one: fw_init/fw_step over the host
 * board, compiled with ASan + UBSan + libFuzzer's coverage; nothing of it is stubbed. Its reset is
 * a copy of memory: fuzz/fw_state.h puts every static variable of the firmware into two sections,
 * which are saved after the harness's boot sequence and copied back before each input. */
#include "fw_harness.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "boards/host/host_board.h"
#include "modules/fw.h"
#include "modules/link.h"
#include "modules/params.h"
#include "modules/vehicle.h"

#include <blimp/mavlink.h>

/* The firmware's parser state on one port as far as framing goes (MAVLink library
 * mavlink_frame_char_buffer: what it does with each byte does not depend on CRCs or keys). */
typedef struct {
    uint8_t phase; /* FRAMING_* */
    bool v2;
    uint8_t len;
    uint16_t left; /* bytes still to come in FRAMING_COUNT */
} framing_t;
enum { FRAMING_IDLE = 0, FRAMING_LEN, FRAMING_FLAGS, FRAMING_COUNT };

static struct {
    uint64_t now_us;
    uint32_t tx_dropped;
    uint32_t params_gen;     /* the parameter generation last checked */
    framing_t rx[HAL_SERIAL_PORTS];
    size_t pending[HAL_SERIAL_PORTS];
} H;

_Noreturn void fuzz_fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "\n==fuzz== property broken at t=%llu us: ", (unsigned long long)H.now_us);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    abort();
}

uint64_t fuzz_now_us(void) { return H.now_us; }

/* ---- the firmware's memory ------------------------------------------------------------------ */

/* Linker-made bounds of the sections of fw_state.h (weak: a section no firmware file uses is absent). */
extern char __start_fuzz_fw_bss[] __attribute__((weak)), __stop_fuzz_fw_bss[] __attribute__((weak));
extern char __start_fuzz_fw_data[] __attribute__((weak)), __stop_fuzz_fw_data[] __attribute__((weak));

typedef struct {
    char *start;
    size_t size;
    char *pristine; /* as the process started (never run) */
    char *booted;   /* after the boot sequence */
} region_t;
static region_t regions[2];

/* The sections hold ASan's redzones between the variables: copied and hashed without ASan's checks
 * (whose shadow memory the copy leaves as it is). */
__attribute__((no_sanitize("address"))) static void raw_copy(void *dst, const void *src, size_t n)
{
#if defined(__x86_64__)
    __asm__ volatile("rep movsb" : "+D"(dst), "+S"(src), "+c"(n) : : "memory");
#else
    volatile char *d = dst;
    const volatile char *s = src;
    while (n--) *d++ = *s++;
#endif
}

static uint64_t mix(uint64_t h, uint64_t v) { return (h ^ v) * 0x100000001B3ull; }

__attribute__((no_sanitize("address"))) static uint64_t raw_hash(uint64_t h, const void *p, size_t n)
{
    const volatile unsigned char *b = p;
    for (size_t k = 0; k < n; k++) h = mix(h, b[k]);
    return h;
}

static void regions_init(void)
{
    regions[0] = (region_t){__start_fuzz_fw_bss, (size_t)(__stop_fuzz_fw_bss - __start_fuzz_fw_bss), 0, 0};
    regions[1] = (region_t){__start_fuzz_fw_data, (size_t)(__stop_fuzz_fw_data - __start_fuzz_fw_data), 0, 0};
    if (regions[0].size < sizeof(mavlink_status_t))
        fuzz_fail("harness: the firmware's state is not in fuzz_fw_bss (fuzz/fw_state.h not forced in?)");
    for (int k = 0; k < 2; k++) {
        region_t *r = &regions[k];
        r->pristine = malloc(r->size + 1u);
        r->booted = malloc(r->size + 1u);
        if (!r->pristine || !r->booted) fuzz_fail("harness: out of memory");
        raw_copy(r->pristine, r->start, r->size);
    }
}

static void regions_load(bool pristine)
{
    for (int k = 0; k < 2; k++) raw_copy(regions[k].start, pristine ? regions[k].pristine : regions[k].booted, regions[k].size);
}

/* ---- checks --------------------------------------------------------------------------------- */

static void check_params(void);

static void quiet_sensors(void)
{
    /* at rest, level, 1 m above the floor: the estimators run and report healthy */
    static const float gyro[3] = {0.0f, 0.0f, 0.0f};
    static const float accel[3] = {0.0f, 0.0f, -9.80665f}; /* FRD: the specific force points up */
    host_set_imu(gyro, accel, true);
    host_set_altimeter(1.0f, true);
}

void fuzz_boot(void)
{
    host_board_reset();
    memset(&H, 0, sizeof H);
    host_set_time_us(0);
    quiet_sensors();
    fw_init(0);
    H.params_gen = params_generation();
    check_params();
}

static void framing_byte(framing_t *f, uint8_t c)
{
    switch (f->phase) {
    case FRAMING_IDLE:
        if (c == MAVLINK_STX || c == MAVLINK_STX_MAVLINK1) {
            f->v2 = c == MAVLINK_STX;
            f->phase = FRAMING_LEN;
        }
        break;
    case FRAMING_LEN: /* then seq, sysid, compid, msgid (v1: 1 byte), payload, CRC */
        f->len = c;
        f->left = (uint16_t)(4u + c + 2u);
        f->phase = f->v2 ? FRAMING_FLAGS : FRAMING_COUNT;
        break;
    case FRAMING_FLAGS: /* an unknown incompat flag drops the frame here */
        f->left = (uint16_t)(f->left + 1u + 2u + ((c & MAVLINK_IFLAG_SIGNED) ? MAVLINK_SIGNATURE_BLOCK_LEN : 0u));
        f->phase = (c & ~MAVLINK_IFLAG_MASK) ? FRAMING_IDLE : FRAMING_COUNT;
        break;
    default:
        if (--f->left == 0) f->phase = FRAMING_IDLE;
        break;
    }
}

void fuzz_inject(uint8_t port, const uint8_t *data, size_t len)
{
    size_t n = host_serial_inject(port, data, len);
    for (size_t k = 0; k < n; k++) framing_byte(&H.rx[port], data[k]);
    H.pending[port] += n;
}

size_t fuzz_open_frame(uint8_t port)
{
    framing_t f = H.rx[port];
    size_t n = 0;
    for (; f.phase != FRAMING_IDLE; n++) framing_byte(&f, 0);
    return n;
}

void fuzz_close_frame(uint8_t port)
{
    static const uint8_t zeros[MAVLINK_MAX_PACKET_LEN];
    size_t n = fuzz_open_frame(port);
    if (n) fuzz_inject(port, zeros, n);
}

size_t fuzz_pending(uint8_t port) { return H.pending[port]; }

static void check_params(void)
{
    for (int id = 0; id < PARAM_COUNT; id++) {
        const param_def_t *d = param_def((param_id_t)id);
        float v = param_get((param_id_t)id);
        if (!d) fuzz_fail("parameter %d has no definition", id);
        if (!isfinite(v) || v < d->min || v > d->max)
            fuzz_fail("parameter %s = %g outside [%g, %g]", d->name, (double)v, (double)d->min, (double)d->max);
        if (d->type != PARAM_TYPE_FLOAT && v != floorf(v))
            fuzz_fail("integer parameter %s = %g", d->name, (double)v);
    }
}

static void check_rotors(void)
{
    const vehicle_status_t *v = vehicle_status();
    float board[HAL_ROTOR_COUNT];
    host_rotors_get(board);
    for (int i = 0; i < HAL_ROTOR_COUNT; i++) {
        /* the mixer's output (what telemetry reports) and what the board was told to do */
        if (!isfinite(v->rotor[i]) || v->rotor[i] < -1.0f || v->rotor[i] > 1.0f)
            fuzz_fail("rotor %d command %g outside [-1, 1]", i, (double)v->rotor[i]);
        if (!v->armed && (v->rotor[i] != 0.0f || board[i] != 0.0f))
            fuzz_fail("rotor %d at %g while disarmed", i, (double)v->rotor[i]);
    }
}

#define TRACE_MAX 4096
static struct {
    bool on;
    int run;                      /* 0: after the copy, 1: after a fresh boot */
    size_t n[2];
    uint64_t step[2][TRACE_MAX];  /* per iteration: the firmware's memory and what it sent */
} T;

/* CRC-16/MCRF4XX (X.25) by table: the ground station's own, not the firmware's lib/crc16. */
static uint16_t gs_crc_table[256];

static void gs_crc_init(void)
{
    for (unsigned b = 0; b < 256u; b++) {
        uint16_t c = (uint16_t)b;
        for (int k = 0; k < 8; k++) c = (c & 1u) ? (uint16_t)((c >> 1) ^ 0x8408u) : (uint16_t)(c >> 1);
        gs_crc_table[b] = c;
    }
}

static uint16_t gs_crc_step(uint16_t crc, uint8_t b) { return (uint16_t)((crc >> 8) ^ gs_crc_table[(crc ^ b) & 0xFFu]); }

/* Everything the blimp sent in this iteration: whole MAVLink 2 frames with a good CRC, one after the
 * other from the first byte, the last one ending with the iteration. */
static uint8_t out_buf[HOST_SERIAL_BUF];

static uint64_t check_output(uint64_t hash)
{
    uint32_t dropped = link_stats()->tx_dropped;
    bool whole = dropped == H.tx_dropped; /* a full transmit buffer cuts frames: not a fault */
    H.tx_dropped = dropped;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        size_t n = host_serial_take(p, out_buf, sizeof out_buf); /* all of it: the buffer's size */
        if (T.on) hash = raw_hash(mix(hash, p), out_buf, n);
        for (size_t at = 0; whole && at < n;) {
            const uint8_t *f = out_buf + at;
            if (f[0] != MAVLINK_STX)
                fuzz_fail("port %u: the blimp sent a byte outside any frame (0x%02x)", p, f[0]);
            if (n - at < MAVLINK_NUM_NON_PAYLOAD_BYTES) fuzz_fail("port %u: the blimp's output ends inside a frame", p);
            if (f[2] & ~MAVLINK_IFLAG_MASK) fuzz_fail("port %u: the blimp sent unknown incompat flags 0x%02x", p, f[2]);
            size_t body = MAVLINK_CORE_HEADER_LEN + 1u + f[1]; /* magic .. payload */
            size_t size = body + 2u + ((f[2] & MAVLINK_IFLAG_SIGNED) ? MAVLINK_SIGNATURE_BLOCK_LEN : 0u);
            if (n - at < size) fuzz_fail("port %u: the blimp's output ends inside a frame", p);
            const mavlink_msg_entry_t *e = mavlink_get_msg_entry((uint32_t)f[7] | ((uint32_t)f[8] << 8) | ((uint32_t)f[9] << 16));
            uint16_t crc = 0xFFFFu;
            for (size_t k = 1; k < body; k++) crc = gs_crc_step(crc, f[k]);
            if (e) crc = gs_crc_step(crc, e->crc_extra);
            if (!e || (crc & 0xFFu) != f[body] || (crc >> 8) != f[body + 1u])
                fuzz_fail("port %u: the blimp sent a frame with a bad CRC", p);
            at += size;
        }
    }
    return hash;
}

/* ---- the reset check (FUZZ_CHECK_RESET) ------------------------------------------------------ */

static void trace_step(uint64_t out_hash)
{
    if (!T.on || T.n[T.run] == TRACE_MAX) return;
    uint64_t h = out_hash;
    for (int k = 0; k < 2; k++) h = raw_hash(h, regions[k].start, regions[k].size);
    T.step[T.run][T.n[T.run]++] = h;
}

void fuzz_step(uint64_t dt_us)
{
    H.now_us += dt_us;
    host_set_time_us(H.now_us);
    quiet_sensors();
    fw_step(H.now_us);
    H.pending[0] = H.pending[1] = 0; /* the budget covers what was injected (FUZZ_RX_BUDGET) */
    uint64_t out = check_output(0xCBF29CE484222325ull);
    /* Every write to the parameter values (defaults, load, param_try_set) bumps the generation, so
     * the table is checked whenever it may have changed; the end of each input checks it again. */
    if (params_generation() != H.params_gen) {
        H.params_gen = params_generation();
        check_params();
    }
    check_rotors();
    if (T.on) {
        float board[HAL_ROTOR_COUNT];
        host_rotors_get(board);
        trace_step(raw_hash(out, board, sizeof board));
    }
}

static void run_checked(const fuzz_harness_t *h, const uint8_t *data, size_t size)
{
    h->run(data, size);
    check_params();
}

int fuzz_execute(const fuzz_harness_t *h, const uint8_t *data, size_t size)
{
    static bool booted, check_reset;
    static void *state;
    if (!booted) {
        gs_crc_init();
        regions_init();
        h->boot();
        for (int k = 0; k < 2; k++) raw_copy(regions[k].booted, regions[k].start, regions[k].size);
        state = malloc(sizeof H + h->state_size);
        if (!state) fuzz_fail("harness: out of memory");
        memcpy(state, &H, sizeof H);
        if (h->state_size) memcpy((char *)state + sizeof H, h->state, h->state_size);
        check_reset = getenv("FUZZ_CHECK_RESET") != NULL;
        booted = true;
    }
    /* the firmware and the harness as the boot sequence left them */
    regions_load(false);
    memcpy(&H, state, sizeof H);
    if (h->state_size) memcpy(h->state, (char *)state + sizeof H, h->state_size);
    if (!check_reset) {
        run_checked(h, data, size);
        return 0;
    }
    T.on = true;
    T.n[0] = T.n[1] = 0;
    T.run = 0;
    run_checked(h, data, size);
    /* and after a fresh boot: the firmware's memory as the process started, then the boot sequence */
    T.on = false;
    regions_load(true);
    h->boot();
    T.on = true;
    T.run = 1;
    run_checked(h, data, size);
    T.on = false;
    if (T.n[0] != T.n[1])
        fuzz_fail("reset: %zu iterations after the copy, %zu after a fresh boot", T.n[0], T.n[1]);
    for (size_t k = 0; k < T.n[0]; k++) {
        if (T.step[0][k] != T.step[1][k])
            fuzz_fail("reset: iteration %zu of the input differs after the copy from after a fresh boot "
                      "(firmware memory or bytes sent)", k + 1u);
    }
    return 0;
}
