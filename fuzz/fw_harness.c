/* The firmware under fuzzing and the properties checked after every main-loop iteration (see
 * fw_harness.h; docs/fuzzing.md). The firmware is the real one: fw_init/fw_step over the host board,
 * compiled with ASan + UBSan + libFuzzer's coverage; nothing of it is stubbed. */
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
    /* a second parser, the ground station's, over everything the blimp sends */
    mavlink_message_t out_msg[HAL_SERIAL_PORTS];
    mavlink_status_t out_status[HAL_SERIAL_PORTS];
    uint32_t tx_dropped;
    uint32_t params_gen;     /* the parameter generation last checked */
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
    (void)host_serial_inject(port, data, len);
}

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

/* Everything the blimp sent in this iteration: whole frames with a good CRC, nothing else. */
static void check_output(void)
{
    uint32_t dropped = link_stats()->tx_dropped;
    bool whole = dropped == H.tx_dropped; /* a full transmit buffer cuts frames: not a fault */
    H.tx_dropped = dropped;
    uint8_t buf[1024];
    for (uint8_t p = 0; p < HAL_SERIAL_PORTS; p++) {
        mavlink_status_t *st = &H.out_status[p];
        if (!whole) memset(st, 0, sizeof *st);
        size_t n;
        while ((n = host_serial_take(p, buf, sizeof buf)) > 0) {
            for (size_t k = 0; k < n; k++) {
                mavlink_message_t msg;
                mavlink_status_t rs;
                bool between = st->parse_state == MAVLINK_PARSE_STATE_UNINIT ||
                               st->parse_state == MAVLINK_PARSE_STATE_IDLE;
                if (whole && between && buf[k] != MAVLINK_STX)
                    fuzz_fail("port %u: the blimp sent a byte outside any frame (0x%02x)", p, buf[k]);
                uint8_t r = mavlink_frame_char_buffer(&H.out_msg[p], st, buf[k], &msg, &rs);
                if (whole && r == MAVLINK_FRAMING_BAD_CRC)
                    fuzz_fail("port %u: the blimp sent a frame with a bad CRC", p);
            }
        }
        if (whole && st->parse_state != MAVLINK_PARSE_STATE_IDLE)
            fuzz_fail("port %u: the blimp's output ends inside a frame", p);
    }
}

void fuzz_step(uint64_t dt_us)
{
    H.now_us += dt_us;
    host_set_time_us(H.now_us);
    quiet_sensors();
    fw_step(H.now_us);
    check_output();
    /* Every write to the parameter values (defaults, load, param_try_set) bumps the generation, so
     * the table is checked whenever it may have changed; fuzz_end checks it once more regardless. */
    if (params_generation() != H.params_gen) {
        H.params_gen = params_generation();
        check_params();
    }
    check_rotors();
}

void fuzz_end(void) { check_params(); }
