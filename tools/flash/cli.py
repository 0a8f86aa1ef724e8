"""blimp-flash: put a firmware image on a blimp and ask a running blimp what it runs.
  blimp-flash write IMAGE --port /dev/ttyUSB0   through the STM32 system-memory bootloader (AN3155)
  blimp-flash dfu IMAGE                         through USB DFU with dfu-util (when installed)
  blimp-flash info IMAGE                        the image header (board, version, dialect, CRC)
  blimp-flash version URL                       AUTOPILOT_VERSION of a running blimp (MAVLink)
  blimp-flash hil --blimps N                    N flashed images in QEMU flying simulated airframes
An image is refused before anything is erased when its header is missing or corrupt, or names
another chip or board; the storage sectors (parameters, signing key) are never erased."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tools.flash import image as img
from tools.flash.bootloader import CHIPS, Bootloader, FlashError, flash_image, progress_bar


def _load_image(path: str) -> tuple[bytes, img.ImageHeader]:
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise FlashError(f"cannot read image {path}: {e.strerror}") from None
    try:
        return data, img.parse(data)
    except img.ImageError as e:
        raise FlashError(f"{path}: {e}") from None


def _open_serial(port: str, baud: int):
    import serial  # pyserial

    try:
        return serial.Serial(port, baud, bytesize=8, parity=serial.PARITY_EVEN, stopbits=1,
                             timeout=0.05)
    except (serial.SerialException, OSError) as e:
        raise FlashError(f"cannot open serial port {port}: {e}") from None


def _enter_bootloader_lines(ser) -> None:
    """The usual USB-UART wiring: DTR -> NRST (active low), RTS -> BOOT0 (AN2606 boot pattern)."""
    try:
        ser.rts = False          # RTS asserted drives BOOT0 high through the adapter's inverter
        ser.dtr = True           # reset
        time.sleep(0.1)
        ser.dtr = False
        time.sleep(0.3)
    except OSError as e:
        raise FlashError(f"cannot drive DTR/RTS on {ser.port}: {e}") from None


def cmd_write(a: argparse.Namespace) -> int:
    data, h = _load_image(a.image)
    ser = _open_serial(a.port, a.baud)
    try:
        if a.reset_lines:
            _enter_bootloader_lines(ser)
        bl = Bootloader(ser, name=a.port, ack_timeout_s=a.timeout)
        bl.sync()
        version, _ = bl.get()
        chip = bl.get_id()
        print(f"bootloader v{version >> 4}.{version & 0xF}, chip id 0x{chip:03x} "
              f"({CHIPS.get(chip, 'unknown')})", file=sys.stderr)
        try:
            img.check_target(h, chip_id=chip)
        except img.ImageError as e:
            raise FlashError(str(e)) from None
        # the board: from the image already on the device, when it has one
        on_device = bl.read_memory(h.load_address + img.HEADER_OFFSET, img.HEADER_SIZE)
        try:
            current = img.parse(b"\xff" * img.HEADER_OFFSET + on_device, check_crc=False)
        except img.ImageError:
            current = None     # blank or foreign firmware: nothing to compare with
        if current is not None and current.board_id != h.board_id and not a.force_board:
            raise FlashError(f"the device runs firmware for {current.board_name}, the image is for "
                             f"{h.board_name}: refusing to flash (--force-board to override)")
        keep = (h.keep_start, h.keep_end) if h.keep_end > h.keep_start else None
        result = flash_image(bl, data, h.load_address, keep,
                             progress=None if a.quiet else progress_bar(), go=not a.no_go)
    finally:
        ser.close()
    print(f"flashed and verified: {h.board_name}, firmware {h.version_text}, "
          f"{result['written']} blocks written, {result['verified']} verified, sectors "
          f"{result['sectors']} erased{'' if a.no_go else ', started'}", file=sys.stderr)
    return 0


def cmd_dfu(a: argparse.Namespace) -> int:
    data, h = _load_image(a.image)
    tool = shutil.which("dfu-util")
    if tool is None:
        raise FlashError("dfu-util is not installed (Debian: apt-get install dfu-util); "
                         "or flash over serial with `blimp-flash write`")
    # two downloads around the storage sectors, so DfuSe erases neither of them
    parts = [(h.load_address, data)]
    if h.keep_end > h.keep_start:
        cut0, cut1 = h.keep_start - h.load_address, h.keep_end - h.load_address
        parts = [(h.load_address, data[:cut0]), (h.keep_end, data[cut1:])]
    with tempfile.TemporaryDirectory() as tmp:
        for i, (addr, chunk) in enumerate(parts):
            f = Path(tmp) / f"part{i}.bin"
            f.write_bytes(chunk)
            leave = ":leave" if i == len(parts) - 1 else ""
            cmd = [tool, "-a", "0", "-d", "0483:df11", "-s", f"0x{addr:08x}{leave}", "-D", str(f)]
            print(" ".join(cmd), file=sys.stderr)
            proc = subprocess.run(cmd)
            if proc.returncode != 0:
                raise FlashError(f"dfu-util failed (exit {proc.returncode}) writing 0x{addr:08x}: "
                                 "is the board in DFU mode (BOOT0 high, USB connected)?")
    print(f"flashed over DFU: {h.board_name}, firmware {h.version_text}", file=sys.stderr)
    return 0


def cmd_info(a: argparse.Namespace) -> int:
    _, h = _load_image(a.image)
    print(f"board {h.board_name} (0x{h.board_id:04x}), chip 0x{h.chip_id:03x}, firmware "
          f"{h.version_text} (0x{h.fw_version:08x}), dialect {h.dialect_crc:08x}, "
          f"{h.image_size} bytes at 0x{h.load_address:08x}, crc {h.image_crc:08x} ok")
    return 0


def query_version(url: str, timeout_s: float = 5.0) -> tuple[int, int]:
    """(sysid, flight_sw_version) from the first blimp that answers a request for
    AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE 148) at url (pymavlink URL: tcp:, udpin:, serial)."""
    from pymavlink import mavutil

    import mavlink_dialect  # before mavutil: it sets MAVLINK20

    d = mavlink_dialect.load()
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, input=False,
                                      retries=0, autoreconnect=False)
    mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        deadline = time.monotonic() + timeout_s
        next_ask, target = 0.0, None
        while time.monotonic() < deadline:
            if target is not None and time.monotonic() >= next_ask:
                req = mav.command_long_encode(target, 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                                              d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
                conn.write(req.pack(mav))
                next_ask = time.monotonic() + 0.5
            raw = conn.recv(4096)
            if not raw:
                time.sleep(0.01)
                continue
            for m in mav.parse_buffer(bytes(raw)) or []:
                if m.get_type() == "HEARTBEAT" and target is None:
                    target = m.get_srcSystem()
                elif m.get_type() == "AUTOPILOT_VERSION":
                    return m.get_srcSystem(), m.flight_sw_version
    finally:
        conn.close()
    raise FlashError(f"no AUTOPILOT_VERSION from {url} within {timeout_s:.0f} s "
                     "(no blimp there, or it only obeys signed requests)")


def cmd_version(a: argparse.Namespace) -> int:
    sysid, v = query_version(a.url, a.timeout)
    print(f"blimp {sysid}: firmware {img.version_text(v)} (0x{v:08x})")
    return 0


def cmd_hil(a: argparse.Namespace) -> int:
    from tools.flash.hil import run_swarm

    if not 1 <= a.blimps <= 12:
        print(f"blimp-flash hil: --blimps must be in 1..12, got {a.blimps}", file=sys.stderr)
        return 2
    try:
        return run_swarm(a.blimps, a.seed, a.scenario, a.host, a.mavlink_port_base, a.duration)
    except KeyboardInterrupt:
        return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="blimp-flash", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="flash through the STM32 serial bootloader (AN3155)")
    w.add_argument("image")
    w.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    w.add_argument("--baud", type=int, default=115200)
    w.add_argument("--timeout", type=float, default=1.0, help="[s] to wait for each ACK")
    w.add_argument("--reset-lines", action="store_true",
                   help="enter the bootloader by DTR (reset) and RTS (BOOT0)")
    w.add_argument("--no-go", action="store_true", help="do not start the firmware after")
    w.add_argument("--force-board", action="store_true",
                   help="flash even when the device runs firmware for another board")
    w.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    w.set_defaults(fn=cmd_write)
    f = sub.add_parser("dfu", help="flash through USB DFU with dfu-util")
    f.add_argument("image")
    f.set_defaults(fn=cmd_dfu)
    i = sub.add_parser("info", help="show an image's header")
    i.add_argument("image")
    i.set_defaults(fn=cmd_info)
    v = sub.add_parser("version", help="ask a running blimp for its firmware version")
    v.add_argument("url", help="pymavlink URL: tcp:HOST:PORT, udpin:0.0.0.0:14550, /dev/ttyUSB0")
    v.add_argument("--timeout", type=float, default=5.0)
    v.set_defaults(fn=cmd_version)
    h = sub.add_parser("hil", help="fly N flashed images in QEMU over HIL (docs/board.md)")
    h.add_argument("--blimps", type=int, default=3, help="number of boards (1..12)")
    h.add_argument("--seed", type=int, default=0)
    h.add_argument("--scenario", default="line", help="a blimp-sitl scenario (line, vee, ...)")
    h.add_argument("--host", default="127.0.0.1")
    h.add_argument("--mavlink-port-base", type=int, default=14560,
                   help="blimp k's radio on UDP host:base+k")
    h.add_argument("--duration", type=float, default=float("inf"),
                   help="[s] of wall-clock time (default: until Ctrl-C)")
    h.set_defaults(fn=cmd_hil)
    a = p.parse_args(argv)
    try:
        return a.fn(a)
    except FlashError as e:
        print(f"blimp-flash: error: {e}", file=sys.stderr)
        if a.cmd in ("write", "dfu"):
            print("blimp-flash: FAILED: the device does not hold a verified image", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("blimp-flash: interrupted: the device does not hold a verified image",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
