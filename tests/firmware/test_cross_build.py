"""The portable firmware (firmware/lib, firmware/modules) compiles for the Cortex-M4F with
arm-none-eabi-gcc, -Wall -Wextra -Werror, and uses no heap (no malloc/free family symbols)."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from tests.firmware.conftest import REPO

ARM_BUILD = REPO / "build" / "firmware" / "arm"
HEAP = {"malloc", "calloc", "realloc", "free", "_sbrk", "sbrk"}


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc missing: make setup installs it")
def test_portable_code_cross_compiles_without_heap():
    subprocess.run(["make", "-s", "--no-print-directory", "fw-arm"], cwd=REPO, check=True,
                   capture_output=True)
    objects = sorted(ARM_BUILD.glob("*.o"))
    sources = sorted((REPO / "firmware").glob("lib/*.c")) + sorted(
        (REPO / "firmware").glob("modules/*.c"))
    assert {o.stem for o in objects} >= {s.stem for s in sources}
    nm = subprocess.run(["arm-none-eabi-nm", "-u", *map(str, objects)], capture_output=True,
                        text=True, check=True).stdout
    undefined = {line.split()[-1] for line in nm.splitlines() if line.strip().startswith("U")}
    assert not (undefined & HEAP), f"heap use: {undefined & HEAP}"
    # the objects really are ARM Thumb code for a hard-float ABI
    head = subprocess.run(["arm-none-eabi-readelf", "-h", "-A", str(objects[0])],
                          capture_output=True, text=True, check=True).stdout
    assert "ARM" in head and "VFPv4" in head
