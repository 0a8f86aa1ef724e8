"""blimp-flash (tools/flash) against the device-side AN3155 simulator (tests/flash/an3155_sim.py)
on a pseudo-terminal, and the third-party stm32loader through the same simulator, so that the
simulator is checked by someone else's reading of AN3155. Every failure must end in a clear error
and exit status 1; a failed write is never reported as success."""

from __future__ import annotations

import os
import struct
import time

import pytest
import serial

from tests.flash.an3155_sim import FLASH_BASE, An3155Device, Faults
from tools.flash import image as img
from tools.flash.cli import main

STORAGE = slice(0x4000, 0xC000)            # sectors 1-2 in the simulator's flash array


def flash_with_cli(tmp_path, data: bytes, dev: An3155Device, *extra: str) -> int:
    f = tmp_path / "blimp.bin"
    f.write_bytes(data)
    return main(["write", str(f), "--port", dev.port, "--timeout", "0.3", "-q", *extra])


def outside_storage(mem: bytes | bytearray, n: int) -> bytes:
    return bytes(mem[:STORAGE.start]) + bytes(mem[STORAGE.stop:n])


def test_flasher_writes_verifies_and_starts_the_image_keeping_storage(tmp_path, image, capsys):
    saved = bytes(range(256)) * 128                 # parameters already on the board
    with An3155Device(flash=b"\xff" * STORAGE.start + saved) as dev:
        assert flash_with_cli(tmp_path, image, dev) == 0
        assert outside_storage(dev.flash, len(image)) == outside_storage(image, len(image))
        assert bytes(dev.flash[STORAGE.start:STORAGE.start + len(saved)]) == saved
        assert sorted(set(dev.log.erased_sectors)) == [0, 3, 4]   # never 1, 2 (storage)
        assert dev.log.writes[-1][0] == FLASH_BASE   # the vector table's block goes last
        assert dev.log.go_address == FLASH_BASE
    assert "flashed and verified" in capsys.readouterr().err


def test_flasher_uses_plain_erase_when_the_device_has_no_extended_erase(tmp_path, image):
    with An3155Device(Faults(extended_erase=False)) as dev:
        assert flash_with_cli(tmp_path, image, dev) == 0
        assert 0x43 in dev.log.commands and 0x44 not in dev.log.commands
        assert outside_storage(dev.flash, len(image)) == outside_storage(image, len(image))


def _corrupt(data: bytes) -> bytes:
    b = bytearray(data)
    b[0x5000 + 0xC000] ^= 0x01                   # one bit of code
    return bytes(b)


def _no_header(data: bytes) -> bytes:
    b = bytearray(data)
    b[img.HEADER_OFFSET:img.HEADER_OFFSET + 4] = b"XXXX"
    return bytes(b)


def _other_board_on_device(data: bytes) -> bytes:
    b = bytearray(data)
    struct.pack_into("<H", b, img.HEADER_OFFSET + 6, 0x0999)
    return bytes(b)


@pytest.mark.parametrize("case, make_image, faults, device_flash, message", [
    # a flipped bit in the file: refused before anything is erased
    ("corrupt image", _corrupt, Faults(), None, "CRC mismatch"),
    # a truncated download
    ("truncated image", lambda d: d[:-100], Faults(), None, "truncated"),
    # not our firmware at all
    ("no header", _no_header, Faults(), None, "no image header"),
    # the device is another chip (STM32F42x): refused after Get ID, before erasing
    ("wrong chip id", lambda d: d, Faults(chip_id=0x419), None, "chip id 0x413"),
    # the device runs firmware for another board
    ("wrong board", lambda d: d, Faults(), "other-board", "refusing to flash"),
    # the device refuses one block in the middle of the write
    ("NACK mid-write", lambda d: d, Faults(nack_write_at=FLASH_BASE + 0x10000), None,
     "Write Memory at 0x08010000: the bootloader refused (NACK)"),
    # a block the device acknowledged but did not program: verify catches it
    ("write lost", lambda d: d, Faults(drop_writes_at=FLASH_BASE + 0xC000), None,
     "verify failed at 0x0800c"),
    # nothing answers on the port
    ("silent port", lambda d: d, Faults(silent=True), None, "no answer from the STM32 bootloader"),
])
def test_failures_end_in_a_clear_error_never_in_success(tmp_path, image, capsys, case, make_image,
                                                        faults, device_flash, message):
    initial = _other_board_on_device(image) if device_flash == "other-board" else None
    with An3155Device(faults, flash=initial) as dev:
        rc = flash_with_cli(tmp_path, make_image(image), dev)
        erased = list(dev.log.erased_sectors)
        go = dev.log.go_address
    err = capsys.readouterr().err
    assert rc == 1, case
    assert message in err, err
    assert "FAILED" in err and "flashed and verified" not in err
    assert go is None                             # a failed image is never started
    if case in ("corrupt image", "truncated image", "no header", "wrong chip id", "wrong board"):
        assert erased == []                       # refused before touching the flash


def _stm32loader():
    return pytest.importorskip("stm32loader.bootloader",
                               reason="stm32loader (PyPI, a test dependency) is not installed")


def test_stm32loader_flashes_and_verifies_through_the_simulator(image):
    stl = _stm32loader()
    # stm32loader's own library: Get, Get ID, Extended Erase, Write Memory, Read Memory, Go.
    # A plain pyserial port (no DTR/RTS toggling on a pty); 8N1 because Linux refuses to re-set
    # PARENB on a pseudo-terminal when stm32loader changes the timeout (no wire: parity is moot).
    with An3155Device() as dev:
        port = serial.Serial(dev.port, 115200, timeout=1)
        try:
            boot = stl.Stm32Bootloader(port, verbosity=0, show_progress=None)
            boot.reset_from_system_memory()
            assert boot.get() == 0x31
            assert boot.extended_erase
            assert boot.get_id() == 0x413
            boot.erase_memory(pages=None)            # mass erase (0x44 with 0xFFFF)
            boot.write_memory_data(FLASH_BASE, image)
            read = boot.read_memory_data(FLASH_BASE, len(image))
            stl.Stm32Bootloader.verify_data(read, image)
            boot.go(FLASH_BASE)
            # the simulator serves the pty from its own thread: give it the time to take the Go
            deadline = time.monotonic() + 10.0
            while dev.log.go_address is None and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            port.close()
        assert bytes(dev.flash[:len(image)]) == image
        assert dev.log.mass_erases == 1 and dev.log.go_address == FLASH_BASE


def test_stm32loader_sees_a_nack_from_the_simulator(image):
    stl = _stm32loader()
    # the simulator's refusal reaches another client as AN3155 says: NACK, not silence
    with An3155Device(Faults(nack_write_at=FLASH_BASE)) as dev:
        port = serial.Serial(dev.port, 115200, timeout=1)
        try:
            boot = stl.Stm32Bootloader(port, verbosity=0, show_progress=None)
            boot.reset_from_system_memory()
            boot.get()
            with pytest.raises(stl.CommandError, match="NACK"):
                boot.write_memory(FLASH_BASE, image[:256])
        finally:
            port.close()


def test_info_prints_the_header(tmp_path, image, capsys):
    f = tmp_path / "blimp.bin"
    f.write_bytes(image)
    assert main(["info", str(f)]) == 0
    out = capsys.readouterr().out
    assert "stm32f405 blimp board v1" in out and "chip 0x413" in out and "crc" in out


def test_dfu_without_dfu_util_says_how_to_get_it(tmp_path, image, capsys, monkeypatch):
    f = tmp_path / "blimp.bin"
    f.write_bytes(image)
    monkeypatch.setenv("PATH", str(tmp_path))      # no dfu-util on this PATH
    assert main(["dfu", str(f)]) == 1
    assert "dfu-util is not installed" in capsys.readouterr().err


def test_unopenable_port_is_a_clear_error(tmp_path, image, capsys):
    f = tmp_path / "blimp.bin"
    f.write_bytes(image)
    missing = os.path.join(str(tmp_path), "ttyNOPE")
    assert main(["write", str(f), "--port", missing, "-q"]) == 1
    assert "cannot open serial port" in capsys.readouterr().err


def test_what_the_flasher_leaves_in_flash_boots_in_qemu(tmp_path, image):
    # the chain end to end: blimp-flash writes the image through AN3155, and the bytes the
    # (simulated) chip then holds, storage sectors included, boot as a blimp in QEMU
    from tools.flash.qemu import QemuBlimp, qemu_missing_reason

    reason = qemu_missing_reason()
    if reason:
        pytest.skip(reason)
    with An3155Device() as dev:
        assert flash_with_cli(tmp_path, image, dev) == 0
        flashed = bytes(dev.flash[:len(image)])
    f = tmp_path / "flashed.bin"
    f.write_bytes(flashed)
    with QemuBlimp(image=f) as q:
        hb = q.wait_for("HEARTBEAT", 0, timeout_s=10)
    assert hb is not None and hb.type == q.dialect.MAV_TYPE_AIRSHIP
