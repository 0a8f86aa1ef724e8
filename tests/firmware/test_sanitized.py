"""The firmware tests once more on the ASan + UBSan build of the same sources
(build/firmware/host-san), in a child pytest with the sanitizer runtimes preloaded into Python.
Any sanitizer report aborts the child (halt_on_error, -fno-sanitize-recover), failing this test."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.firmware.conftest import REPO, VARIANT, build_firmware

HERE = Path(__file__).resolve().parent


def runtime(name: str) -> str:
    path = subprocess.run(["gcc", f"-print-file-name={name}"], capture_output=True,
                          text=True).stdout.strip()
    return path if os.path.isabs(path) and os.path.exists(path) else ""


@pytest.mark.skipif(VARIANT != "host", reason="already running on the sanitizer build")
def test_firmware_suite_under_asan_and_ubsan():
    asan, ubsan = runtime("libasan.so"), runtime("libubsan.so")
    assert asan and ubsan, "gcc's libasan/libubsan not found"
    build_firmware("fw-san")
    env = dict(os.environ, BLIMP_FW_VARIANT="host-san", LD_PRELOAD=f"{asan}:{ubsan}",
               ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    me = f"{HERE / Path(__file__).name}::test_firmware_suite_under_asan_and_ubsan"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(HERE), "--deselect", me],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, tail
    assert "passed" in proc.stdout and "ERROR: AddressSanitizer" not in proc.stderr, tail
