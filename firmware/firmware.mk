# Firmware build rules, included by the top-level Makefile. Sources are found by wildcard, so a new
# file in firmware/lib, firmware/modules or a board folder needs no edit here.
#   build/firmware/host/libblimpfw.so     portable firmware + boards/host, for pytest (ctypes)
#   build/firmware/host-san/libblimpfw.so the same under ASan + UBSan
#   build/firmware/arm/portable.stamp     every portable source compiled with arm-none-eabi-gcc
# Portable code (lib/, modules/) never includes a board header (DESIGN.md contract 2); the generated
# MAVLink headers come in with -isystem so that our code builds with -Wall -Wextra -Werror.
FW_DIR := firmware
FW_BUILD := $(BUILD)/firmware
FW_PORTABLE_SRCS := $(wildcard $(FW_DIR)/lib/*.c) $(wildcard $(FW_DIR)/modules/*.c)
FW_HOST_SRCS := $(FW_PORTABLE_SRCS) $(wildcard $(FW_DIR)/boards/host/*.c)
FW_HEADERS := $(wildcard $(FW_DIR)/lib/*.h $(FW_DIR)/modules/*.h $(FW_DIR)/hal/*.h $(FW_DIR)/boards/*/*.h)
FW_GEN := $(FW_BUILD)/gen
FW_INCLUDES := -I$(FW_DIR) -I$(FW_GEN) -isystem $(BUILD)/mavlink/c
FW_WARN := -std=c11 -Wall -Wextra -Werror -Wshadow -Wdouble-promotion
FW_HOST_CFLAGS := $(FW_WARN) -O2 -g -fPIC -fno-math-errno $(FW_INCLUDES)
FW_SAN_CFLAGS := $(FW_WARN) -O1 -g -fPIC -fsanitize=address,undefined -fno-omit-frame-pointer \
                 -fno-sanitize-recover=undefined $(FW_INCLUDES)
ARM_CC := arm-none-eabi-gcc
FW_ARM_CFLAGS := $(FW_WARN) -Os -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard \
                 -ffunction-sections -fdata-sections -fsingle-precision-constant $(FW_INCLUDES)
# Generated firmware sources (parameter table etc.): rules that make them add to FW_GENERATED.
FW_GENERATED :=
# The parameter table (and build/firmware/gen/params.json for the ground station) from params.toml.
FW_GENERATED += $(FW_GEN)/params_table.h
$(FW_GEN)/params_table.h: $(FW_DIR)/params.toml $(FW_DIR)/gen_params.py
	@mkdir -p $(@D)
	$(PY) $(FW_DIR)/gen_params.py $(FW_DIR)/params.toml $(@D)

# The list of sources, rewritten only when it changes, so that removing a file rebuilds too.
FW_SRC_LIST := $(FW_BUILD)/sources.txt
$(shell mkdir -p $(FW_BUILD) && (echo '$(FW_HOST_SRCS)' | cmp -s - $(FW_SRC_LIST) || \
        echo '$(FW_HOST_SRCS)' > $(FW_SRC_LIST)))

$(FW_BUILD)/host/libblimpfw.so: $(FW_SRC_LIST) $(FW_HOST_SRCS) $(FW_HEADERS) $(DIALECT_STAMP) $(FW_GENERATED)
	@mkdir -p $(@D)
	$(CC) $(FW_HOST_CFLAGS) -shared -o $@ $(FW_HOST_SRCS) -lm

$(FW_BUILD)/host-san/libblimpfw.so: $(FW_SRC_LIST) $(FW_HOST_SRCS) $(FW_HEADERS) $(DIALECT_STAMP) $(FW_GENERATED)
	@mkdir -p $(@D)
	$(CC) $(FW_SAN_CFLAGS) -shared -o $@ $(FW_HOST_SRCS) -lm

$(FW_BUILD)/arm/portable.stamp: $(FW_SRC_LIST) $(FW_PORTABLE_SRCS) $(FW_HEADERS) $(DIALECT_STAMP) $(FW_GENERATED)
	@mkdir -p $(@D)
	@for src in $(FW_PORTABLE_SRCS); do \
	  $(ARM_CC) $(FW_ARM_CFLAGS) -c -o $(@D)/$$(basename $$src .c).o $$src || exit 1; done
	@touch $@

.PHONY: fw-host fw-san fw-arm
fw-host: dialect $(FW_BUILD)/host/libblimpfw.so
fw-san: dialect $(FW_BUILD)/host-san/libblimpfw.so
fw-arm: dialect
	@$(SETUP) debs cross
	@$(MAKE) --no-print-directory $(FW_BUILD)/arm/portable.stamp

# SITL: portable firmware + boards/sitl as one shared library for the simulator (sitl/firmware.py
# loads one private copy per blimp). Kept last so that FW_GENERATED has its final value here.
FW_SITL_SRCS := $(FW_PORTABLE_SRCS) $(wildcard $(FW_DIR)/boards/sitl/*.c)
$(FW_BUILD)/sitl/libblimpfw_sitl.so: $(FW_SRC_LIST) $(FW_SITL_SRCS) $(FW_HEADERS) $(DIALECT_STAMP) $(FW_GENERATED)
	@mkdir -p $(@D)
	$(CC) $(FW_HOST_CFLAGS) -shared -o $@ $(FW_SITL_SRCS) -lm

.PHONY: fw-sitl
fw-sitl: dialect $(FW_BUILD)/sitl/libblimpfw_sitl.so

# The STM32F405 flight image (make firmware): rules in the board's folder.
-include $(FW_DIR)/boards/stm32f405/board.mk
