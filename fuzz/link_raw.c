/* libFuzzer harness (a), raw bytes (docs/fuzzing.md; issue 10): the input goes, in slices of up to
 * 300 bytes, into the radio port and then into the wired port, with a main-loop iteration after each
 * slice, so that framing, the CRC and signature checks and the dispatch of both ports (one trusted,
 * one not) see arbitrary bytes. fw_harness.c checks the properties after every iteration. */
#include <stddef.h>
#include <stdint.h>

#include "fw_harness.h"

#define SLICE 300u /* more than the longest frame (280 bytes), less than one iteration's budget */

static void boot(void)
{
    fuzz_boot();
    fuzz_step(FUZZ_DT_US);
}

static void run(const uint8_t *data, size_t size)
{
    for (size_t at = 0; at < size; at += SLICE) {
        size_t n = size - at < SLICE ? size - at : SLICE;
        fuzz_inject(0, data + at, n);
        fuzz_step(FUZZ_DT_US);
        fuzz_inject(1, data + at, n);
        fuzz_step(FUZZ_DT_US);
    }
    /* a frame left open swallows what follows; end it, as line idle would, and let timers run for
     * one iteration (the one that reads the zeros, when a frame was open) */
    if (fuzz_close_frames(3u) == 0) fuzz_step(FUZZ_DT_US);
    fuzz_step(2000000u); /* the parameter save and the setpoint timeout are due */
    fuzz_step(6000000u); /* and the link-loss failsafe */
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const fuzz_harness_t harness = {boot, run, NULL, 0};
    if (size > 16384) return -1; /* keep the input out of the corpus: more is only more of the same */
    return fuzz_execute(&harness, data, size);
}
