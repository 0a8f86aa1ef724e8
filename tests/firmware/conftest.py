"""Fixtures for the firmware tests: the portable firmware + host board built as a shared library
(`make fw-host`) and loaded with ctypes. Tests drive it through the host board's functions
(firmware/boards/host/host_board.h) and the firmware's own entry points."""

from __future__ import annotations

import ctypes
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# BLIMP_FW_VARIANT=host-san runs the same tests on the ASan + UBSan build (test_sanitized.py).
VARIANT = os.environ.get("BLIMP_FW_VARIANT", "host")
LIB = REPO / "build" / "firmware" / VARIANT / "libblimpfw.so"


def build_firmware(target: str = "fw-host") -> None:
    proc = subprocess.run(["make", "--no-print-directory", "-s", target], cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise AssertionError(f"make {target} failed:\n{proc.stdout}\n{proc.stderr}")


@pytest.fixture(scope="session")
def fwlib() -> ctypes.CDLL:
    """The host build of the firmware (one instance per process: tests reset it themselves)."""
    build_firmware("fw-san" if VARIANT == "host-san" else "fw-host")
    return ctypes.CDLL(str(LIB))
