"""The hostbus tests (the STM32 drivers and storage against the chip and flash models) once more
on the ASan + UBSan build of the same sources (build/firmware/hostbus-san), in a child pytest with
the sanitizer runtimes preloaded. Any sanitizer report aborts the child, failing this test."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.board.hostbus import REPO, VARIANT
from tests.firmware.test_sanitized import runtime

HERE = Path(__file__).resolve().parent


@pytest.mark.skipif(VARIANT != "hostbus", reason="already running on the sanitizer build")
def test_hostbus_suite_under_asan_and_ubsan():
    asan, ubsan = runtime("libasan.so"), runtime("libubsan.so")
    assert asan and ubsan, "gcc's libasan/libubsan not found"
    env = dict(os.environ, BLIMP_HOSTBUS_VARIANT="hostbus-san", LD_PRELOAD=f"{asan}:{ubsan}",
               ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    tests = [str(HERE / "test_hostbus_sensors.py"), str(HERE / "test_storage_powercut.py")]
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, tail
    assert "passed" in proc.stdout and "ERROR: AddressSanitizer" not in proc.stderr, tail
