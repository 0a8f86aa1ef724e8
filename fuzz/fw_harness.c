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

static struct {
    uint64_t now_us;
    uint32_t tx_dropped;
    uint32_t params_gen;     /* the parameter generation last checked */
    size_t pending[HAL_SERIAL_PORTS]; /* bytes injected since the last iteration */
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

void fuzz_inject(uint8_t port, const uint8_t *data, size_t len)
{
    H.pending[port] += host_serial_inject(port, data, len);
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

/* Everything the blimp sent in this iteration: whole MAVLink 2 frames with a good CRC, one after the
 * other from the first byte, the last one ending with the iteration, as a second parser, the ground
 * station's (the MAVLink library's mavlink_frame_char_buffer, with its own CRC), reads them byte by
 * byte. Each port's output of an iteration starts between frames (the iteration before must have
 * ended there, or cut a frame when the transmit buffer was full), so the parser starts afresh for
 * each, its state on the stack. */
static uint8_t out_buf[HOST_SERIAL_BUF];

static uint64_t check_output(uint64_t hash)
{
    uint32_t dropped = link_stats()->tx_dropped;
    bool whole = dropped == H.tx_dropped; /* a full transmit buffer cuts frames: not a fault */
    H.tx_dropped = dropped;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        size_t n = host_serial_take(p, out_buf, sizeof out_buf); /* all of it: the buffer's size */
        if (T.on) hash = raw_hash(mix(hash, p), out_buf, n);
        if (!whole) continue;
        mavlink_status_t st;
        mavlink_message_t msg;
        memset(&st, 0, sizeof st);
        memset(&msg, 0, sizeof msg);
        for (size_t k = 0; k < n; k++) {
            if (link_parser_between_frames(&st) && out_buf[k] != MAVLINK_STX)
                fuzz_fail("port %u: the blimp sent a byte outside any frame (0x%02x)", p, out_buf[k]);
            /* no copy of each frame out of the parser (NULL, NULL): only the framing result is used */
            if (mavlink_frame_char_buffer(&msg, &st, out_buf[k], NULL, NULL) == MAVLINK_FRAMING_BAD_CRC)
                fuzz_fail("port %u: the blimp sent a frame with a bad CRC", p);
        }
        if (!link_parser_between_frames(&st)) fuzz_fail("port %u: the blimp's output ends inside a frame", p);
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

int fuzz_close_frames(unsigned ports)
{
    static const uint8_t zeros[MAVLINK_MAX_PACKET_LEN]; /* more than any frame's rest */
    int steps = 0;
    bool unread = false, open = false;
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) unread |= ((ports >> p) & 1u) && H.pending[p] > 0;
    if (unread) { /* the parser is asked about bytes it has read */
        fuzz_step(FUZZ_DT_US);
        steps++;
    }
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        if (((ports >> p) & 1u) && !link_rx_idle(p)) {
            fuzz_inject(p, zeros, sizeof zeros);
            open = true;
        }
    }
    if (!open) return steps;
    fuzz_step(FUZZ_DT_US);
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        if (((ports >> p) & 1u) && !link_rx_idle(p))
            fuzz_fail("harness: %zu zero bytes left the blimp's parser on port %u inside a frame", sizeof zeros, p);
    }
    return steps + 1;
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
