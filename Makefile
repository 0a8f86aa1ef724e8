# Top-level build. Every target does its own set-up (tools/setup.sh), so any one of them works
# alone on a fresh machine. Everything built goes to build/ (git ignores it).
#   make demo    the main job: a simulated swarm with the operator UI
#   make test    the whole test suite
#   make setup   .venv + every Debian package the targets need (as root)
#   make bench   every benchmark in bench/, one result line each
#   make sitl    the firmware built for the simulator board (the shared library blimp-sitl loads)
#   make firmware  the cross build for the flight board
#   make fuzz    every libFuzzer harness for FUZZ_SECONDS (default 60) or FUZZ_RUNS executions each
#                (FUZZ_ARGS=--parallel: at once; docs/fuzzing.md)
SHELL := /bin/bash
BUILD := build
VENV := .venv
PY := $(VENV)/bin/python
SETUP := tools/setup.sh
DIALECT_STAMP := $(BUILD)/mavlink/xml.sha256

include firmware/firmware.mk
include fuzz/fuzz.mk
FUZZ_SECONDS ?= 60

.PHONY: all setup venv test demo bench sitl firmware dialect fuzz clean help
all: sitl

help:
	@sed -n 's/^#   //p' Makefile

setup:
	@$(SETUP) debs build cross bench qemu fuzz ui
	@$(SETUP) venv

venv:
	@$(SETUP) venv

$(DIALECT_STAMP): mavlink_dialect/blimp.xml mavlink_dialect/__init__.py | venv
	@$(PY) -m mavlink_dialect generate

dialect: venv $(DIALECT_STAMP)

test: venv dialect
	@$(SETUP) debs build cross bench qemu fuzz ui
	@$(MAKE) --no-print-directory fw-host fw-arm fw-stm32
	@$(PY) -m pytest

demo: venv dialect
	@$(PY) tools/demo.py

bench: venv dialect
	@$(SETUP) debs build cross bench qemu
	@$(PY) bench/run_all.py

sitl: venv dialect
	@$(MAKE) --no-print-directory fw-sitl

firmware: venv
	@$(MAKE) --no-print-directory fw-stm32

fuzz: venv dialect
	@$(SETUP) debs build fuzz
	@$(MAKE) --no-print-directory fuzz-build
	@$(PY) fuzz/run.py --seconds $(FUZZ_SECONDS) $(if $(FUZZ_RUNS),--runs $(FUZZ_RUNS)) $(FUZZ_ARGS)

clean:
	rm -rf $(BUILD)
