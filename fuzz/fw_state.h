/* Forced into every firmware file of the fuzz build (clang -include, fuzz/fuzz.mk), never into the
 * harnesses' own files: every variable with static storage that a firmware file defines (globals,
 * file statics, function statics, the MAVLink library's channel buffers) lies in one of these two
 * sections. fw_harness.c saves them once after boot and copies them back before each input: the
 * whole of the firmware's state, by construction (docs/fuzzing.md "Throughput"). */
#pragma clang section bss = "fuzz_fw_bss" data = "fuzz_fw_data"
