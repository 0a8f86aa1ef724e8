"""Host side of the STM32 system-memory bootloader's USART protocol (ST AN3155: 2 synchronisation
with 0x7F, 3.1 Get, 3.3 Get ID, 3.4 Read Memory, 3.5 Go, 3.6 Write Memory, 3.7 Erase, 3.8 Extended
Erase) over pyserial, 8 data bits, even parity, and `flash_image`: erase the sectors an image covers
(never the storage it asks to keep), write 256-byte blocks (the vector table's block last), read
every block back to verify, then Go."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from functools import reduce
from typing import Protocol

ACK, NACK = 0x79, 0x1F
FLASH_BASE = 0x08000000
# STM32F40x/41x flash sectors (RM0090 3.3): 4 x 16 KiB, 64 KiB, 7 x 128 KiB
F4_SECTORS = [16 * 1024] * 4 + [64 * 1024] + [128 * 1024] * 7
BLOCK = 256
CHIPS = {0x413: "STM32F405/407/415/417", 0x419: "STM32F42x/43x", 0x431: "STM32F411",
         0x410: "STM32F10x medium density", 0x440: "STM32F030x8"}


class FlashError(RuntimeError):
    """Flashing failed: the message says where and why. Nothing about the device is assumed good."""


class Port(Protocol):
    """What the protocol needs of a port: pyserial's Serial opened with a short read timeout
    (the timeout is never changed afterwards: Linux refuses to re-set parity on a pty)."""

    def write(self, data: bytes) -> int | None: ...
    def read(self, n: int = 1) -> bytes: ...
    def reset_input_buffer(self) -> None: ...


def _xor(data: bytes | bytearray, start: int = 0) -> int:
    return reduce(lambda a, b: a ^ b, data, start)


def sectors_for(start: int, end: int, keep: tuple[int, int] | None = None) -> list[int]:
    """F4 sector numbers that [start, end) touches, minus any sector inside keep=[a, b)."""
    out, addr = [], FLASH_BASE
    for k, size in enumerate(F4_SECTORS):
        lo, hi = addr, addr + size
        addr = hi
        if hi <= start or lo >= end:
            continue
        if keep and keep[0] <= lo and hi <= keep[1]:
            continue
        if keep and lo < keep[1] and keep[0] < hi:
            raise FlashError(f"storage range 0x{keep[0]:08x}-0x{keep[1]:08x} does not cover whole "
                             f"sectors (sector {k} is 0x{lo:08x}-0x{hi:08x})")
        out.append(k)
    return out


class Bootloader:
    """One AN3155 session on an open port (8E1, any baud the device auto-detects)."""

    def __init__(self, port: Port, name: str = "port", ack_timeout_s: float = 1.0) -> None:
        self.port, self.name, self.ack_timeout_s = port, name, ack_timeout_s
        self.version = 0
        self.commands: list[int] = []

    # ---- framing ----
    def _read(self, n: int, timeout_s: float) -> bytes:
        deadline, out = time.monotonic() + timeout_s, b""
        while len(out) < n and time.monotonic() < deadline:
            out += self.port.read(n - len(out))
        return out

    def _ack(self, what: str, timeout_s: float | None = None) -> None:
        timeout_s = timeout_s or self.ack_timeout_s
        r = self._read(1, timeout_s)
        if not r:
            raise FlashError(f"{what}: no answer from the bootloader on {self.name} "
                             f"within {timeout_s:.1f} s")
        if r[0] == NACK:
            raise FlashError(f"{what}: the bootloader refused (NACK)")
        if r[0] != ACK:
            raise FlashError(f"{what}: unexpected reply 0x{r[0]:02x} (expected ACK 0x79)")

    def _command(self, code: int, what: str) -> None:
        self.port.write(bytes([code, code ^ 0xFF]))
        self._ack(what)

    def _read_exact(self, n: int, what: str) -> bytes:
        data = self._read(n, self.ack_timeout_s)
        if len(data) != n:
            raise FlashError(f"{what}: {len(data)} of {n} bytes arrived")
        return data

    def _address(self, addr: int, what: str) -> None:
        raw = addr.to_bytes(4, "big")
        self.port.write(raw + bytes([_xor(raw)]))
        self._ack(f"{what} at 0x{addr:08x}")

    # ---- AN3155 commands ----
    def sync(self, attempts: int = 3) -> None:
        """AN3155 2: 0x7F lets the device measure the baud rate; ACK (or NACK if already synced)."""
        self.port.reset_input_buffer()
        for _ in range(attempts):
            self.port.write(b"\x7f")
            r = self._read(1, self.ack_timeout_s)
            if r and r[0] in (ACK, NACK):
                return
        raise FlashError(
            f"no answer from the STM32 bootloader on {self.name} after {attempts} tries: is it "
            "wired (TX/RX crossed, 8E1), BOOT0 high and the board reset? (or try --reset-lines)")

    def get(self) -> tuple[int, list[int]]:
        """AN3155 3.1: bootloader version and the supported commands."""
        self._command(0x00, "Get")
        n = self._read_exact(1, "Get")[0]
        data = self._read_exact(n + 1, "Get")
        self._ack("Get (end)")
        self.version, self.commands = data[0], list(data[1:])
        return self.version, self.commands

    def get_id(self) -> int:
        """AN3155 3.3: the product id (0x413 for the STM32F405)."""
        self._command(0x02, "Get ID")
        n = self._read_exact(1, "Get ID")[0]
        pid = int.from_bytes(self._read_exact(n + 1, "Get ID"), "big")
        self._ack("Get ID (end)")
        return pid

    def read_memory(self, addr: int, n: int) -> bytes:
        """AN3155 3.4: up to 256 bytes."""
        if not 1 <= n <= 256:
            raise ValueError("read 1..256 bytes")
        self._command(0x11, "Read Memory")
        self._address(addr, "Read Memory")
        self.port.write(bytes([n - 1, (n - 1) ^ 0xFF]))
        self._ack(f"Read Memory length at 0x{addr:08x}")
        return self._read_exact(n, f"Read Memory at 0x{addr:08x}")

    def write_memory(self, addr: int, data: bytes) -> None:
        """AN3155 3.6: up to 256 bytes, a multiple of 4 (padded with 0xFF, the erased value)."""
        if not 1 <= len(data) <= 256:
            raise ValueError("write 1..256 bytes")
        data = data + b"\xff" * (-len(data) % 4)
        self._command(0x31, "Write Memory")
        self._address(addr, "Write Memory")
        n = len(data) - 1
        self.port.write(bytes([n]) + data + bytes([_xor(data, n)]))
        self._ack(f"Write Memory at 0x{addr:08x}", timeout_s=max(self.ack_timeout_s, 2.0))

    def erase(self, sectors: list[int]) -> None:
        """AN3155 3.8 Extended Erase (two-byte numbers) or 3.7 Erase, whichever the device has."""
        if not sectors:
            return
        timeout = 5.0 + 4.0 * len(sectors)   # a 128 KiB sector takes up to 4 s (DS8626)
        if 0x44 in self.commands:
            self._command(0x44, "Extended Erase")
            n = len(sectors) - 1
            payload = n.to_bytes(2, "big") + b"".join(s.to_bytes(2, "big") for s in sectors)
            self.port.write(payload + bytes([_xor(payload)]))
            self._ack(f"Extended Erase of sectors {sectors}", timeout_s=timeout)
        elif 0x43 in self.commands:
            self._command(0x43, "Erase")
            payload = bytes([len(sectors) - 1, *sectors])
            self.port.write(payload + bytes([_xor(payload)]))
            self._ack(f"Erase of sectors {sectors}", timeout_s=timeout)
        else:
            raise FlashError("the bootloader offers neither Erase (0x43) nor Extended Erase (0x44)")

    def go(self, addr: int) -> None:
        """AN3155 3.5: jump to the application (its vector table at addr)."""
        self._command(0x21, "Go")
        self._address(addr, "Go")


def progress_bar(stream=sys.stderr) -> Callable[[str, int, int], None]:
    """A one-line progress bar: callback(stage, done, total)."""
    state: dict = {"stage": None, "pct": -1}

    def show(stage: str, done: int, total: int) -> None:
        width = 30
        filled = width * done // max(total, 1)
        pct = 100 * done // max(total, 1)
        if state["stage"] == stage and state["pct"] == pct:
            return
        if state["stage"] not in (None, stage):
            stream.write("\n")
        state["stage"], state["pct"] = stage, pct
        stream.write(f"\r{stage:>7} [{'#' * filled}{'.' * (width - filled)}] "
                     f"{100 * done // max(total, 1):3d}%")
        if done >= total:
            stream.write("\n")
            state["stage"], state["pct"] = None, -1
        stream.flush()

    return show


def flash_image(bl: Bootloader, image: bytes, base: int, keep: tuple[int, int] | None,
                progress: Callable[[str, int, int], None] | None = None, go: bool = True) -> dict:
    """Erase, write, verify, go. Raises FlashError at the first thing that is not right."""
    progress = progress or (lambda *a: None)
    end = base + len(image)
    blocks = []
    for off in range(0, len(image), BLOCK):
        addr = base + off
        chunk = image[off:off + BLOCK]
        if keep and keep[0] <= addr < keep[1]:
            continue                       # storage: neither erased nor written
        blocks.append((addr, chunk))
    sectors = sectors_for(base, end, keep)
    progress("erase", 0, 1)
    bl.erase(sectors)
    progress("erase", 1, 1)
    # the block holding the vector table goes last: an interrupted write leaves no bootable image
    order = [b for b in blocks if b[0] != base] + [b for b in blocks if b[0] == base]
    to_write = [b for b in order if b[1] != b"\xff" * len(b[1])]
    for i, (addr, chunk) in enumerate(to_write):
        bl.write_memory(addr, chunk)
        progress("write", i + 1, len(to_write))
    for i, (addr, chunk) in enumerate(blocks):
        got = bl.read_memory(addr, len(chunk))
        if got != chunk:
            bad = next(k for k in range(len(chunk)) if got[k] != chunk[k])
            raise FlashError(f"verify failed at 0x{addr + bad:08x}: read 0x{got[bad]:02x}, "
                             f"image has 0x{chunk[bad]:02x}: the flash does NOT hold this image")
        progress("verify", i + 1, len(blocks))
    if go:
        bl.go(base)
    return {"sectors": sectors, "written": len(to_write), "verified": len(blocks)}
