# Top-level build. Every target does its own set-up (tools/setup.sh), so any one of them works
# alone on a fresh machine. Everything built goes to build/ (git ignores it).
#   make demo    the main job: a simulated swarm with the operator UI
#   make test    the whole test suite
#   make setup   .venv + every Debian package the targets need (as root)
#   make bench   every benchmark in bench/, one result line each
#   make sitl    the firmware built for the host (shared library used by tests and the simulator)
#   make firmware  the cross build for the flight board
SHELL := /bin/bash
BUILD := build
VENV := .venv
PY := $(VENV)/bin/python
SETUP := tools/setup.sh
DIALECT_STAMP := $(BUILD)/mavlink/xml.sha256

include firmware/firmware.mk

.PHONY: all setup venv test demo bench sitl firmware dialect clean help
all: sitl

help:
	@sed -n '3,10p' Makefile

setup:
	@$(SETUP) debs build cross bench qemu ui
	@$(SETUP) venv

venv:
	@$(SETUP) venv

$(DIALECT_STAMP): mavlink_dialect/blimp.xml mavlink_dialect/__init__.py | venv
	@$(PY) -m mavlink_dialect generate

dialect: venv $(DIALECT_STAMP)

test: venv dialect
	@$(SETUP) debs build cross bench qemu ui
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

clean:
	rm -rf $(BUILD)
