"""The flashed image in QEMU: `qemu-system-arm -M netduinoplus2` (STM32F405) boots the very .bin
that blimp-flash writes, its USART1 (firmware port 0, radio) and USART2 (port 1, wired) on TCP
sockets, its monitor on a third (to read RAM, e.g. the board's loop counters); the storage sectors
can be preloaded (tools/flash/storage.py). Messages are parsed with pymavlink and the blimp
dialect. Used by tools/flash/hil.py, tests/board/ and bench/bench_firmware_qemu.py."""

from __future__ import annotations

import ctypes
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import mavlink_dialect

REPO = Path(__file__).resolve().parents[2]
STORAGE_ADDR = 0x08004000          # flash sectors 1-2 (boards/stm32f405/board.h)
OUT = REPO / "build" / "firmware" / "stm32f405"
IMAGE = OUT / "blimp.bin"
ELF = OUT / "blimp.elf"
QEMU = "qemu-system-arm"


def qemu_missing_reason() -> str | None:
    if shutil.which(QEMU) is None:
        return ("qemu-system-arm is not installed: `tools/setup.sh debs qemu` (run by `make test` "
                "as root) installs it")
    return None


def build_image() -> None:
    proc = subprocess.run(["make", "--no-print-directory", "-s", "fw-stm32"], cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise AssertionError(f"make fw-stm32 failed:\n{proc.stdout}\n{proc.stderr}")


def _die_with_parent() -> None:
    """In the child before exec: QEMU gets SIGTERM when the process that started it dies
    (Linux prctl PR_SET_PDEATHSIG), so a crashed test leaves no emulator behind."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def _free_ports(n: int) -> list[int]:
    """n distinct free TCP ports (held open together while chosen, so they differ)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def symbol_address(name: str) -> int:
    out = subprocess.run(["arm-none-eabi-nm", str(ELF)], capture_output=True, text=True,
                         check=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16)
    raise KeyError(name)


class QemuBlimp:
    """One emulated board. `icount` "shift=3,align=on" keeps guest time on the wall clock;
    "shift=0" makes one guest nanosecond one instruction (for counting)."""

    def __init__(self, image: Path = IMAGE, icount: str = "shift=3,align=on",
                 storage: bytes | None = None) -> None:
        """storage: bytes loaded at flash sector 1 (0x08004000) before boot, e.g. two sectors
        of records from tools/flash/storage.py."""
        self.dialect = mavlink_dialect.load()
        self._tmp = tempfile.TemporaryDirectory(prefix="blimp-qemu-")
        *self.ports, self.monitor_port = _free_ports(3)
        cmd = [QEMU, "-M", "netduinoplus2", "-nographic", "-kernel", str(image),
               "-icount", icount,
               "-monitor", f"tcp:127.0.0.1:{self.monitor_port},server=on,wait=off"]
        for p in self.ports:
            cmd += ["-serial", f"tcp:127.0.0.1:{p},server=on,wait=off"]
        if storage is not None:
            blob = Path(self._tmp.name) / "storage.bin"
            blob.write_bytes(storage)
            cmd += ["-device", f"loader,file={blob},addr=0x{STORAGE_ADDR:08x},force-raw=on"]
        # QEMU's own messages to a file: a pipe nobody reads could fill and stall it
        self.log_path = Path(self._tmp.name) / "qemu.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        self.socks: list[socket.socket] = []
        self._monitor: socket.socket | None = None
        try:
            for p in self.ports:
                self.socks.append(self._connect(p))
        except BaseException:
            self.close()
            raise
        self.mavs = [self.dialect.MAVLink(None, srcSystem=255, srcComponent=190)
                     for _ in self.ports]
        self._pending: list[list] = [[] for _ in self.ports]

    def _connect(self, port: int) -> socket.socket:
        deadline = time.monotonic() + 10
        while True:
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=1)
                s.setblocking(False)
                return s
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    out = self.log_path.read_text(errors="replace")
                    raise RuntimeError(f"QEMU did not open its serial port {port}: {out}") from None
                time.sleep(0.05)

    def close(self) -> None:
        for s in self.socks:
            s.close()
        if self._monitor:
            self._monitor.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        self._tmp.cleanup()

    def __enter__(self) -> QemuBlimp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- MAVLink ----
    def send(self, msg, port: int = 0) -> None:
        self.socks[port].sendall(msg.pack(self.mavs[port]))

    def send_raw(self, data: bytes, port: int = 0) -> None:
        self.socks[port].sendall(data)

    def recv_raw(self, port: int = 0) -> bytes:
        """The bytes the board sent on port since the last call (unparsed)."""
        out = b""
        while True:
            try:
                data = self.socks[port].recv(65536)
            except BlockingIOError:
                return out
            if not data:
                return out
            out += data

    def poll(self, port: int = 0) -> list:
        """Every message received on port since the last poll (wait_for's leftovers first)."""
        out, self._pending[port] = self._pending[port], []
        return out + (self.mavs[port].parse_buffer(self.recv_raw(port)) or [])

    def wait_for(self, mtype: str, port: int = 0, timeout_s: float = 10.0, pred=None):
        """The first message of that type (satisfying pred) within timeout_s, else None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msgs = self.poll(port)
            for i, m in enumerate(msgs):
                if m.get_type() == mtype and (pred is None or pred(m)):
                    self._pending[port] = msgs[i + 1:] + self._pending[port]
                    return m
            time.sleep(0.005)
        return None

    # ---- monitor (HMP) ----
    def read_words(self, addr: int, count: int) -> list[int]:
        """count 32-bit words of guest memory at addr (HMP `xp`)."""
        if self._monitor is None:
            self._monitor = socket.create_connection(("127.0.0.1", self.monitor_port), timeout=5)
            self._drain_monitor(0.3)
        self._monitor.sendall(f"xp /{count}wx 0x{addr:08x}\n".encode())
        text = self._drain_monitor(0.3)
        words = []
        for line in text.splitlines():
            if ":" in line and line.strip().startswith("0000"):
                words += [int(w, 16) for w in line.split(":", 1)[1].split()]
        return words[:count]

    def _drain_monitor(self, quiet_s: float) -> str:
        assert self._monitor is not None
        self._monitor.settimeout(quiet_s)
        buf = b""
        while True:
            try:
                chunk = self._monitor.recv(65536)
            except TimeoutError:
                return buf.decode(errors="replace")
            if not chunk:
                return buf.decode(errors="replace")
            buf += chunk
