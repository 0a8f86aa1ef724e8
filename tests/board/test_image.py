"""The STM32F405 image (make fw-stm32, issue 8): built from clean without a single warning (the
flags make warnings errors: -Werror, --fatal-warnings), within the bars (flash <= 128 KiB, static
RAM <= 32 KiB), a valid image header the flasher and ground station read, and a start-up that
enables the FPU before any C runs (ARMv7-M CPACR)."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from tools.flash import image as img
from tools.flash.qemu import REPO

pytestmark = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                                reason="arm-none-eabi-gcc missing: `tools/setup.sh debs cross`")


@dataclass
class Build:
    out: Path      # the folder holding blimp.{elf,bin,hex}
    log: str       # everything make printed

    @property
    def elf(self) -> Path:
        return self.out / "blimp.elf"

    @property
    def bin(self) -> Path:
        return self.out / "blimp.bin"


@pytest.fixture(scope="module")
def clean_build(tmp_path_factory) -> Build:
    """The whole image built from nothing into a private folder (other builds may be running)."""
    out = tmp_path_factory.mktemp("stm32f405")
    proc = subprocess.run(["make", "--no-print-directory", "-j2", "fw-stm32", f"STM32_OUT={out}"],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    return Build(out, proc.stdout + proc.stderr)


def test_build_is_warning_free_with_warnings_as_errors(clean_build):
    assert "warning:" not in clean_build.log.lower()
    assert "-Werror" in clean_build.log and "--fatal-warnings" in clean_build.log
    for out in ("blimp.elf", "blimp.bin", "blimp.hex"):
        assert (clean_build.out / out).stat().st_size > 0


def test_image_is_within_the_flash_and_ram_bars(clean_build):
    flash, ram = img.usage(clean_build.elf)
    report = re.search(r"flash (\d+) B .* static RAM (\d+) B", clean_build.log)
    assert report, "the size report is printed"
    assert (int(report[1]), int(report[2])) == (flash, ram)
    assert 0 < flash <= img.FLASH_BAR
    assert 0 < ram <= img.RAM_BAR


def test_header_names_board_chip_version_dialect_and_crc(clean_build):
    data = clean_build.bin.read_bytes()
    h = img.parse(data)   # checks size and CRC
    link_c = (REPO / "firmware/modules/link.c").read_text()
    version = int(re.search(r"#define LINK_FW_VERSION (0x[0-9A-Fa-f]+)", link_c)[1], 16)
    sha = (REPO / "build/mavlink/xml.sha256").read_text().strip()
    cases = [
        (h.board_id, 0x0405),                    # the stm32f405 board
        (h.chip_id, 0x413),                      # AN3155 Get ID of the STM32F405
        (h.fw_version, version),                 # what AUTOPILOT_VERSION reports
        (h.dialect_crc, int(sha[:8], 16)),       # the dialect it speaks
        (h.load_address, 0x08000000),            # flash base
        ((h.keep_start, h.keep_end), (0x08004000, 0x0800C000)),   # storage: sectors 1-2
    ]
    for got, want in cases:
        assert got == want
    assert data[h.keep_start - h.load_address:h.keep_end - h.load_address] == b"\xff" * 0x8000


def test_hex_holds_the_same_bytes_as_the_bin(clean_build):
    data = clean_build.bin.read_bytes()
    mem, base = {}, 0
    for line in (clean_build.out / "blimp.hex").read_text().split():
        n, addr, kind = int(line[1:3], 16), int(line[3:7], 16), int(line[7:9], 16)
        payload = bytes.fromhex(line[9:9 + 2 * n])
        if kind == 4:
            base = int.from_bytes(payload, "big") << 16
        elif kind == 0:
            for i, b in enumerate(payload):
                mem[base + addr + i] = b
    assert bytes(mem[0x08000000 + i] for i in range(len(data))) == data


def test_fpu_is_enabled_before_any_c_runs(clean_build):
    data = clean_build.bin.read_bytes()
    sp, reset = int.from_bytes(data[0:4], "little"), int.from_bytes(data[4:8], "little")
    assert sp == 0x20020000                      # top of the 128 KiB SRAM
    assert reset & 1 and 0x08000000 < reset < 0x08004000   # Thumb, in sector 0
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", "--start-address", hex(reset & ~1),
                          "--stop-address", hex((reset & ~1) + 0x20), str(clean_build.elf)],
                         capture_output=True, text=True, check=True).stdout
    body = dis.split("<Reset_Handler>:")[1]
    first_store = body.index("str")
    # the first instructions: load CPACR's address, set CP10/CP11 (0xF << 20), store, and only
    # then branch to the C start-up
    assert "orr.w\tr1, r1, #15728640" in body[:first_store]
    assert first_store < body.index("b.w")
    pool = int(re.search(r"ldr\tr0, \[pc, #\d+\]\s+@ \(([0-9a-f]+)", body)[1], 16)
    assert int.from_bytes(data[pool - 0x08000000:][:4], "little") == 0xE000ED88   # SCB->CPACR
