"""A device-side simulator of the STM32 system-memory bootloader's USART protocol, written from ST's
application note AN3155 ("USART protocol used in the STM32 bootloader", rev 14: 2 synchronisation
0x7F, 3.1 Get, 3.2 Get Version, 3.3 Get ID, 3.4 Read Memory, 3.5 Go, 3.6 Write Memory, 3.7 Erase,
3.8 Extended Erase) for an STM32F405 (PID 0x413, flash sectors of RM0090 3.3), on a pseudo-terminal.
Kept apart from the flasher (tools/flash/), which shares no code with it; faults can be injected."""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field

ACK, NACK = 0x79, 0x1F
FLASH_BASE, FLASH_SIZE = 0x08000000, 1024 * 1024
RAM_BASE, RAM_SIZE = 0x20000000, 128 * 1024
SECTOR_SIZES = [16 * 1024] * 4 + [64 * 1024] + [128 * 1024] * 7   # RM0090 table 5
SECTOR_STARTS = [FLASH_BASE + sum(SECTOR_SIZES[:k]) for k in range(len(SECTOR_SIZES))]
BOOTLOADER_VERSION = 0x31
CMD_GET, CMD_GET_VERSION, CMD_GET_ID = 0x00, 0x01, 0x02
CMD_READ, CMD_GO, CMD_WRITE, CMD_ERASE, CMD_EXT_ERASE = 0x11, 0x21, 0x31, 0x43, 0x44
CMD_WP, CMD_WUP, CMD_RP, CMD_RUP = 0x63, 0x73, 0x82, 0x92


@dataclass
class Faults:
    """What to break, for the tests."""
    chip_id: int = 0x413            # reported by Get ID
    silent: bool = False            # never answers anything
    nack_write_at: int | None = None  # NACK the Write Memory whose address is this
    drop_writes_at: int | None = None  # ACK that write but program nothing (a flash fault)
    extended_erase: bool = True     # False: the device offers Erase (0x43) instead of 0x44


@dataclass
class Log:
    commands: list[int] = field(default_factory=list)
    erased_sectors: list[int] = field(default_factory=list)
    mass_erases: int = 0
    writes: list[tuple[int, int]] = field(default_factory=list)   # (address, length)
    go_address: int | None = None


class An3155Device:
    """The bootloader of one STM32F405 behind a pseudo-terminal; `port`: the path to open."""

    def __init__(self, faults: Faults | None = None, flash: bytes | None = None) -> None:
        self.faults = faults or Faults()
        self.flash = bytearray(b"\xff" * FLASH_SIZE)
        if flash:
            self.flash[:len(flash)] = flash
        self.ram = bytearray(RAM_SIZE)
        self.log = Log()
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._rx = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._synced = False

    def __enter__(self) -> An3155Device:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        os.close(self._master)
        os.close(self._slave)

    # ---- byte I/O on the pty master ----
    class _Stopped(Exception):
        pass

    def _byte(self, timeout: float = 2.0) -> int:
        deadline = time.monotonic() + timeout
        while not self._rx:
            if self._stop.is_set():
                raise self._Stopped
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            r, _, _ = select.select([self._master], [], [], min(left, 0.05))
            if r:
                try:
                    self._rx += os.read(self._master, 4096)
                except OSError:
                    raise self._Stopped from None
        b = self._rx[0]
        del self._rx[0]
        return b

    def _bytes(self, n: int) -> bytes:
        return bytes(self._byte() for _ in range(n))

    def _send(self, *data: int | bytes) -> None:
        if self.faults.silent:
            return
        out = b"".join(bytes([d]) if isinstance(d, int) else d for d in data)
        os.write(self._master, out)

    # ---- memory ----
    def _region(self, addr: int, n: int) -> tuple[bytearray, int] | None:
        if FLASH_BASE <= addr and addr + n <= FLASH_BASE + FLASH_SIZE:
            return self.flash, addr - FLASH_BASE
        if RAM_BASE <= addr and addr + n <= RAM_BASE + RAM_SIZE:
            return self.ram, addr - RAM_BASE
        return None

    def _erase_sector(self, k: int) -> None:
        start = SECTOR_STARTS[k] - FLASH_BASE
        self.flash[start:start + SECTOR_SIZES[k]] = b"\xff" * SECTOR_SIZES[k]
        self.log.erased_sectors.append(k)

    # ---- the protocol ----
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    self._step()
                except TimeoutError:
                    continue   # AN3155: a command not completed in time is abandoned
        except self._Stopped:
            return

    def _address(self) -> int | None:
        raw = self._bytes(5)
        if raw[0] ^ raw[1] ^ raw[2] ^ raw[3] != raw[4]:
            return None
        return int.from_bytes(raw[:4], "big")

    def _step(self) -> None:
        b = self._byte(timeout=0.2)
        if not self._synced:
            if b == 0x7F:           # AN3155 2: 0x7F selects the USART, its baud auto-detected
                self._synced = True
                self._send(ACK)
            return                  # anything else before sync is ignored
        cmd, comp = b, self._byte()
        if cmd ^ comp != 0xFF:
            self._send(NACK)
            return
        self.log.commands.append(cmd)
        handler = {
            CMD_GET: self._get, CMD_GET_VERSION: self._get_version, CMD_GET_ID: self._get_id,
            CMD_READ: self._read, CMD_GO: self._go, CMD_WRITE: self._write,
            CMD_ERASE if not self.faults.extended_erase else CMD_EXT_ERASE:
                self._erase if not self.faults.extended_erase else self._ext_erase,
        }.get(cmd)
        if handler is None:
            self._send(NACK)
            return
        handler()

    def _commands(self) -> list[int]:
        erase = CMD_EXT_ERASE if self.faults.extended_erase else CMD_ERASE
        return [CMD_GET, CMD_GET_VERSION, CMD_GET_ID, CMD_READ, CMD_GO, CMD_WRITE, erase,
                CMD_WP, CMD_WUP, CMD_RP, CMD_RUP]

    def _get(self) -> None:                       # AN3155 3.1
        cmds = self._commands()
        self._send(ACK, len(cmds), BOOTLOADER_VERSION, bytes(cmds), ACK)

    def _get_version(self) -> None:               # AN3155 3.2
        self._send(ACK, BOOTLOADER_VERSION, 0x00, 0x00, ACK)

    def _get_id(self) -> None:                    # AN3155 3.3: N = 1, then the PID MSB first
        pid = self.faults.chip_id
        self._send(ACK, 1, bytes([pid >> 8 & 0xFF, pid & 0xFF]), ACK)

    def _read(self) -> None:                      # AN3155 3.4
        self._send(ACK)
        addr = self._address()
        if addr is None or self._region(addr, 1) is None:
            self._send(NACK)
            return
        self._send(ACK)
        n, comp = self._bytes(2)
        if n ^ comp != 0xFF or self._region(addr, n + 1) is None:
            self._send(NACK)
            return
        mem, off = self._region(addr, n + 1)
        self._send(ACK, bytes(mem[off:off + n + 1]))

    def _go(self) -> None:                        # AN3155 3.5
        self._send(ACK)
        addr = self._address()
        if addr is None or self._region(addr, 4) is None:
            self._send(NACK)
            return
        self.log.go_address = addr   # logged before the ACK, so a host that saw it can check
        self._send(ACK)
        self._synced = False                      # the application runs: the bootloader is gone

    def _write(self) -> None:                     # AN3155 3.6
        self._send(ACK)
        addr = self._address()
        if addr is None or addr % 4 or self._region(addr, 1) is None:
            self._send(NACK)
            return
        self._send(ACK)
        n = self._byte()
        data = self._bytes(n + 1)
        checksum = self._byte()
        x = n
        for d in data:
            x ^= d
        region = self._region(addr, n + 1)
        if x != checksum or region is None or (n + 1) % 4 or addr == self.faults.nack_write_at:
            self._send(NACK)
            return
        mem, off = region
        if addr != self.faults.drop_writes_at:
            if mem is self.flash:                 # flash programming only clears bits
                for i, d in enumerate(data):
                    mem[off + i] &= d
            else:
                mem[off:off + n + 1] = data
        self.log.writes.append((addr, n + 1))
        self._send(ACK)

    def _erase(self) -> None:                     # AN3155 3.7: one-byte page (sector) numbers
        self._send(ACK)
        n = self._byte()
        if n == 0xFF:                             # global erase
            if self._byte() != 0x00:
                self._send(NACK)
                return
            self.flash[:] = b"\xff" * FLASH_SIZE
            self.log.mass_erases += 1
            self._send(ACK)
            return
        pages = self._bytes(n + 1)
        x = n
        for p in pages:
            x ^= p
        if self._byte() != x or any(p >= len(SECTOR_SIZES) for p in pages):
            self._send(NACK)
            return
        for p in pages:
            self._erase_sector(p)
        self._send(ACK)

    def _ext_erase(self) -> None:                 # AN3155 3.8: two-byte sector numbers, MSB first
        self._send(ACK)
        hi, lo = self._bytes(2)
        n = hi << 8 | lo
        if n >= 0xFFFD:                           # 0xFFFF mass erase, 0xFFFE / 0xFFFD bank erase
            if self._byte() != hi ^ lo:
                self._send(NACK)
                return
            time.sleep(0.05)
            self.flash[:] = b"\xff" * FLASH_SIZE
            self.log.mass_erases += 1
            self._send(ACK)
            return
        raw = self._bytes(2 * (n + 1))
        x = hi ^ lo
        for r in raw:
            x ^= r
        sectors = [raw[i] << 8 | raw[i + 1] for i in range(0, len(raw), 2)]
        if self._byte() != x or any(s >= len(SECTOR_SIZES) for s in sectors):
            self._send(NACK)
            return
        for s in sectors:
            time.sleep(0.005)                     # erase takes time; the host must wait for ACK
            self._erase_sector(s)
        self._send(ACK)
