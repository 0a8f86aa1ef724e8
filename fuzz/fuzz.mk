# libFuzzer harnesses over the firmware's link (docs/fuzzing.md), included by the top-level Makefile
# after firmware/firmware.mk. The real firmware (portable sources + boards/host) is compiled once
# with clang under ASan + UBSan and libFuzzer's coverage, its state in sections of its own
# (fuzz/fw_state.h), and linked into each harness:
#   build/fuzz/link_raw      (a) raw bytes into both serial ports
#   build/fuzz/link_frames   (b) valid frames from a custom mutator, unkeyed link
#   build/fuzz/link_keyed    (c) the same on a keyed link, frames signed by the harness
FUZZ_DIR := fuzz
FUZZ_BUILD := $(BUILD)/fuzz
FUZZ_CC := clang
FUZZ_SAN := -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer
FUZZ_CFLAGS_NOCOV := $(FW_WARN) -O1 -g $(FUZZ_SAN) $(FW_INCLUDES) -I$(FUZZ_DIR)
FUZZ_CFLAGS := $(FUZZ_CFLAGS_NOCOV) -fsanitize=fuzzer-no-link \
               -fsanitize-coverage-ignorelist=$(FUZZ_DIR)/coverage_ignore.txt
FUZZ_FW_OBJS := $(patsubst %.c,$(FUZZ_BUILD)/obj/%.o,$(FW_HOST_SRCS))
FUZZ_COMMON := $(FUZZ_BUILD)/obj/fuzz/fw_harness.o
FUZZ_TARGETS := $(FUZZ_BUILD)/link_raw $(FUZZ_BUILD)/link_frames $(FUZZ_BUILD)/link_keyed

# Every static variable of a firmware file goes into the sections that the harness saves after boot
# and copies back before each input (fuzz/fw_state.h; docs/fuzzing.md "Throughput").
FUZZ_FW_STATE := -include $(FUZZ_DIR)/fw_state.h
$(FUZZ_FW_OBJS): FUZZ_STATE_FLAGS := $(FUZZ_FW_STATE)

$(FUZZ_BUILD)/obj/%.o: %.c $(FW_HEADERS) $(FUZZ_DIR)/fw_harness.h $(FUZZ_DIR)/fw_state.h $(FUZZ_DIR)/coverage_ignore.txt \
                       $(DIALECT_STAMP) $(FW_GENERATED) $(FUZZ_DIR)/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $(FUZZ_STATE_FLAGS) -c -o $@ $<

# Under ASan + UBSan but without coverage feedback: the pure algorithms of firmware/lib (SHA-256,
# CRC, filters, mixer: tested on their own, their loop counters would only feed the fuzzer noise)
# and the harness's own checks. Coverage stays on the link, the other modules, and the MAVLink
# library they include (docs/fuzzing.md "Throughput").
FUZZ_NOCOV_OBJS := $(patsubst %.c,$(FUZZ_BUILD)/obj/%.o,$(wildcard $(FW_DIR)/lib/*.c)) $(FUZZ_COMMON) \
                   $(patsubst $(FUZZ_BUILD)/%,$(FUZZ_BUILD)/obj/fuzz/%.o,$(FUZZ_TARGETS))
$(FUZZ_NOCOV_OBJS): FUZZ_CFLAGS := $(FUZZ_CFLAGS_NOCOV)

$(FUZZ_BUILD)/obj/fuzz/link_keyed.o: $(FUZZ_DIR)/link_frames.c $(FW_HEADERS) $(FUZZ_DIR)/fw_harness.h \
                                     $(DIALECT_STAMP) $(FW_GENERATED)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -DFUZZ_KEYED=1 -c -o $@ $<

$(FUZZ_TARGETS): $(FUZZ_BUILD)/%: $(FUZZ_BUILD)/obj/fuzz/%.o $(FUZZ_COMMON) $(FUZZ_FW_OBJS)
	$(FUZZ_CC) $(FUZZ_SAN) -fsanitize=fuzzer -o $@ $^ -lm

.PHONY: fuzz-build
fuzz-build: dialect $(FUZZ_TARGETS)

# For tests/fuzz (mutant builds of one firmware file against the objects above).
.PHONY: fuzz-print-flags
fuzz-print-flags:
	@echo "CC=$(FUZZ_CC)"; echo "CFLAGS=$(FUZZ_CFLAGS) $(FUZZ_FW_STATE)"; echo "LDFLAGS=$(FUZZ_SAN) -fsanitize=fuzzer"; \
	  echo "OBJS=$(FUZZ_FW_OBJS)"
