/* What every libFuzzer harness of the firmware's link shares (docs/fuzzing.md; issue 10): boot the
 * real firmware (portable sources + boards/host) afresh for each input, run main-loop iterations with
 * simulated time and quiet sensors, and check the properties that must hold after every iteration:
 * every parameter finite and within [min, max], every rotor command finite and within [-1, 1], and
 * every frame the blimp sends well formed. A broken property prints why and aborts (a crash). */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define FUZZ_DT_US 10000u /* one main-loop period at the default LOOP_RATE_HZ = 100 */

/* Power on with erased storage at time 0. */
void fuzz_boot(void);
/* Bytes from the ground station on a port (what does not fit the receive buffer is dropped). */
void fuzz_inject(uint8_t port, const uint8_t *data, size_t len);
/* Advance the clock by dt_us, run one main-loop iteration, drain and check what the blimp sent, and
 * check the invariants. */
void fuzz_step(uint64_t dt_us);
/* The end of an input: the checks that fuzz_step makes only when something changed, made again. */
void fuzz_end(void);
uint64_t fuzz_now_us(void);
/* Abort with a message naming the broken property (libFuzzer then saves the input). */
_Noreturn void fuzz_fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
