/* What every libFuzzer harness of the firmware's link shares (docs/fuzzing.md; issues 10, 18): the
 * real firmware (portable sources + boards/host), booted once; before each input its whole static
 * state is copied back as it was after that boot (fw_state.h), which FUZZ_CHECK_RESET proves equal
 * to a fresh boot. Main-loop iterations with simulated time and quiet sensors, and the properties
 * that must hold after every iteration: every parameter finite and within [min, max], every rotor
 * command finite and within [-1, 1], and every frame the blimp sends well formed. A broken property
 * prints why and aborts (a crash). */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define FUZZ_DT_US 10000u /* one main-loop period at the default LOOP_RATE_HZ = 100 */
/* Bytes the link reads per port and iteration (LINK_RX_BUDGET of firmware/modules/link.c): what a
 * harness injects between two iterations stays within it, so that one iteration handles all of it. */
#define FUZZ_RX_BUDGET 1024u

/* A harness: the boot sequence it runs once (power on, then what every input starts from), the run
 * of one input, and its own state that the boot sequence sets and the run changes. */
typedef struct {
    void (*boot)(void);
    void (*run)(const uint8_t *data, size_t size);
    void *state;
    size_t state_size;
} fuzz_harness_t;

/* One input: the firmware and the harness's state copied back as the boot sequence left them (run
 * at the first call), the run, then the parameter check once more. With FUZZ_CHECK_RESET set in the
 * environment, each input is run twice, after that copy and after a fresh boot (the firmware's
 * memory as the process started, then the boot sequence), and every iteration of the two must
 * leave the same firmware memory and send the same bytes (else a property failure). */
int fuzz_execute(const fuzz_harness_t *h, const uint8_t *data, size_t size);

/* Power on with erased storage at time 0 (the start of a boot sequence). */
void fuzz_boot(void);
/* Bytes from the ground station on a port (what does not fit the receive buffer is dropped). */
void fuzz_inject(uint8_t port, const uint8_t *data, size_t len);
/* End the frames that the blimp's parsers have left open on the ports in `ports` (bit n: port n), as
 * line idle would, so that the next byte they read is read between frames. Whether a frame is open
 * is the firmware's to say (link_rx_idle, the MAVLink library's parse state) about bytes it has
 * read: when any are pending on those ports, an iteration reads them first. Only where a frame is
 * open, MAVLINK_MAX_PACKET_LEN zero bytes (more than the rest of any frame) and the iteration that
 * reads them, after which the parser must be between frames. Returns the iterations run (0 to 2). */
int fuzz_close_frames(unsigned ports);
/* Bytes injected on a port since the last iteration. */
size_t fuzz_pending(uint8_t port);
/* Advance the clock by dt_us, run one main-loop iteration, drain and check what the blimp sent, and
 * check the invariants. */
void fuzz_step(uint64_t dt_us);
uint64_t fuzz_now_us(void);
/* Abort with a message naming the broken property (libFuzzer then saves the input). */
_Noreturn void fuzz_fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
