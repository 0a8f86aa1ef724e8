"""One MAVLink 2 connection per blimp (DESIGN.md contracts 1 and 6): a small URL factory over
pymavlink's transports (udpin:, udpout:, tcp:, serial device), our dialect's parser explicitly
(no MAVLINK_DIALECT), signing when a key is configured, GCS heartbeat, link quality from
sequence gaps, latency from round trips (a COMMAND_LONG's ACK, or TIMESYNC), reconnection after
loss. Reads and writes never block; opening a transport (TCP connect, serial open) is off the
event loop. A serial port that goes away (a USB adapter unplugged) closes the link with a reason
(`last_error`) and is reopened every retry_s until it is back.
"""

from __future__ import annotations

import errno
import functools
import os
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import mavlink_dialect

_D = mavlink_dialect.load()   # importing mavlink_dialect set MAVLINK20, before mavutil reads it

from pymavlink import mavutil  # noqa: E402

MAV_COMP_ID_AUTOPILOT1 = _D.MAV_COMP_ID_AUTOPILOT1
MAV_COMP_ID_MISSIONPLANNER = _D.MAV_COMP_ID_MISSIONPLANNER
MAV_CMD_REQUEST_MESSAGE = _D.MAV_CMD_REQUEST_MESSAGE
QUALITY_WINDOW_S = 10.0   # LinkStats.quality: delivery ratio over this much of the past


@functools.cache
def verifying_mavlink(dialect) -> type:
    """The dialect's MAVLink class, with a signature verified before any signing stream state
    changes (DESIGN.md contract 6). pymavlink 2.4.50's `check_signature` stores a stream's
    timestamp before it compares the signature, so one frame signed with a wrong key and a
    far-future timestamp, naming a real sender's (link id, system, component), makes every
    genuine frame of that sender an "old timestamp" afterwards (docs/dialect.md, "Signing").
    Here pymavlink's own check runs first on an empty stream table and a zero clock, where only
    the signature can fail; the stateful check (rising timestamps) runs only on a genuine one."""
    base = dialect.MAVLink

    class VerifyingMAVLink(base):
        def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:  # noqa: N803
            sig = self.signing
            streams, clock = sig.stream_timestamps, sig.timestamp
            sig.stream_timestamps, sig.timestamp = {}, 0
            try:
                genuine = base.check_signature(self, msgbuf, srcSystem, srcComponent)
            finally:
                sig.stream_timestamps, sig.timestamp = streams, clock
            return genuine and base.check_signature(self, msgbuf, srcSystem, srcComponent)

    VerifyingMAVLink.__name__ = VerifyingMAVLink.__qualname__ = f"Verifying{base.__name__}"
    return VerifyingMAVLink


def _serial_parts(url: str) -> tuple[str, str] | None:
    """(device, baud text) of a serial URL, unchecked; None for the network URLs."""
    rest = url[len("serial:"):] if url.startswith("serial:") else url
    device, _, rate = rest.partition(",")
    return None if ":" in device or not device else (device, rate)


def serial_device(url: str) -> tuple[str, int] | None:
    """(device, baud) when the URL names a serial device (/dev/ttyUSB0[,BAUD], COM3[,BAUD],
    serial:/dev/ttyUSB0[,BAUD]); None for the network URLs (SCHEME:HOST:PORT)."""
    parts = _serial_parts(url)
    if parts is None:
        return None
    device, rate = parts
    try:
        return device, int(rate) if rate else 57600
    except ValueError:
        raise ValueError(f"{url}: baud rate {rate!r} is not a number") from None


class SerialTransport:
    """A serial device (USB-serial adapter, telemetry radio) with non-blocking byte I/O.
    recv() returns what is waiting (b"" when nothing is); write() puts what the device takes now
    and drops the rest, as a full UART FIFO would (a blocking write would stall the event loop
    on a stuck device); both raise OSError once the device is gone (unplugged: pyserial reports
    a read error or "readiness to read but no data"; a write gives EIO)."""

    def __init__(self, device: str, baud: int):
        import serial  # pyserial, as pymavlink uses it

        self.device = device
        self.baud = baud
        try:
            self.port = serial.Serial(device, baud, timeout=0, write_timeout=0, dsrdtr=False,
                                      rtscts=False, xonxoff=False, exclusive=True)
        except (ValueError, serial.SerialException) as exc:
            code = exc.errno if isinstance(getattr(exc, "errno", None), int) else errno.ENODEV
            why = os.strerror(code) if isinstance(getattr(exc, "errno", None), int) else str(exc)
            raise OSError(code, f"cannot open serial port {device}: {why}") from exc
        self.fd = self.port.fileno()
        self.dropped_bytes = 0

    def recv(self, n: int | None = None) -> bytes:
        return self.port.read(n or 4096)

    def write(self, buf: bytes) -> int:
        data = bytes(buf)
        try:
            n = os.write(self.fd, data)
        except BlockingIOError:
            n = 0
        self.dropped_bytes += len(data) - n
        return n

    def close(self) -> None:
        self.port.close()


def open_transport(url: str, gcs_sysid: int = 255) -> Any:
    """The byte transport for a URL: a SerialTransport for a serial device (/dev/ttyUSB0[,BAUD],
    57600 by default), else pymavlink's (udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT). Only
    its byte I/O is used; parsing is ours (the blimp dialect). May block (TCP connect, serial
    open): call it in a thread. Raises OSError (or ValueError for a malformed URL)."""
    serial_dev = serial_device(url)
    if serial_dev is not None:
        return SerialTransport(*serial_dev)
    return mavutil.mavlink_connection(url, source_system=gcs_sysid,
                                      source_component=MAV_COMP_ID_MISSIONPLANNER, input=False,
                                      retries=0, autoreconnect=False)


@dataclass
class LinkStats:
    connected: bool = False
    rx_messages: int = 0
    rx_bytes: int = 0
    tx_messages: int = 0
    rx_lost: int = 0              # messages missing by sequence number
    bad_packets: int = 0          # CRC or signature failures, garbage
    quality: float = 0.0          # received / (received + lost) over QUALITY_WINDOW_S
    latency_s: float | None = None  # half the TIMESYNC round trip, smoothed
    last_rx_s: float | None = None
    reconnects: int = 0           # successful opens after the first
    open_failures: int = 0        # opens that failed (device missing, connection refused)
    tx_failed: int = 0            # messages the transport did not take whole


class Link:
    """MAVLink 2 to one blimp. `poll(now)` returns the typed messages received since the last
    call; `send(msg)` packs (and signs) one. Time is passed in (`now` in seconds, any clock)."""

    def __init__(self, url: str, target_sysid: int, gcs_sysid: int = 255,
                 signing_key: bytes | None = None, loss_timeout_s: float = 3.0,
                 retry_s: float = 2.0, dialect=None, on_bytes=None, opener=None):
        self.url = url
        # opener(url, gcs_sysid) -> transport (default open_transport; the lockstep simulation
        # opens a World pipe)
        self.opener = opener or open_transport
        # a serial URL: its device (a bad baud rate fails at open(), not here)
        parts = _serial_parts(url)
        self.serial = parts is not None
        self.device = parts[0] if parts is not None else url
        self.datagrams = url.startswith(("udp", "udpin:", "udpout:", "udpbcast:"))
        self.target_sysid = target_sysid
        self.gcs_sysid = gcs_sysid
        self.key = signing_key
        self.loss_timeout_s = loss_timeout_s
        self.retry_s = retry_s
        self.dialect = dialect or mavlink_dialect.load()
        self.on_bytes = on_bytes          # tlog hook: on_bytes(packet_bytes)
        self.mav = self._new_mav()
        self.transport: Any = None
        self.stats = LinkStats()
        self._last_seq: dict[tuple[int, int], int] = {}
        self._window: deque[tuple[float, int]] = deque()   # (time, lost before it) per message
        self._window_lost = 0
        self._last_open_try: float | None = None
        self._timesync_sent: dict[int, float] = {}
        self._ping_sent: float | None = None
        self._ping_msg: Any = None
        self.opened_at_s: float | None = None
        self.opens = 0
        self.last_error: str | None = None   # why the link is down (shown to the operator)

    def _new_mav(self):
        mav = verifying_mavlink(self.dialect)(None, srcSystem=self.gcs_sysid,
                                              srcComponent=MAV_COMP_ID_MISSIONPLANNER)
        mav.robust_parsing = True
        if self.key is not None:
            mav.signing.secret_key = self.key
            mav.signing.link_id = self.target_sysid & 0xFF
            # 10 us units since 2015-01-01 (MAVLink signing epoch): rises across restarts
            mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
            mav.signing.sign_outgoing = True
            # a keyed blimp signs its telemetry; its unsigned heartbeat is still shown
            mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id == 0
        return mav

    # -- connection --------------------------------------------------------------------------

    def open(self, now_s: float) -> None:
        """Open (or reopen) the transport. Blocking for TCP/serial: run it in a thread. On
        failure last_error says why and the exception is raised (the caller retries)."""
        self._last_open_try = now_s
        self.close()
        try:
            transport = self.opener(self.url, self.gcs_sysid)
        except (OSError, ValueError) as exc:
            self.stats.connected = False
            self.stats.open_failures += 1
            if isinstance(exc, OSError) and self.serial and exc.strerror:
                self.last_error = exc.strerror     # "cannot open serial port ...: why"
            elif isinstance(exc, ValueError):
                self.last_error = f"cannot open: {exc}"
            else:
                self.last_error = f"cannot open {self.url}: {exc}"
            raise
        self._reset_parser()          # nothing of the old stream carries into the new one
        self.transport = transport
        self.opened_at_s = now_s
        self.stats.connected = True
        self.last_error = None
        self.opens += 1
        if self.opens > 1:
            self.stats.reconnects += 1

    def _lost(self, what: str, exc: Exception) -> None:
        """The transport failed: close it and say why (the caller reopens after retry_s)."""
        self.stats.connected = False
        self.close()
        if self.serial:
            self.last_error = f"serial port {self.device} gone ({what}: {exc})"
        else:
            self.last_error = f"{self.url}: {what} failed: {exc}"

    def close(self) -> None:
        if self.transport is not None:
            try:
                self.transport.close()
            except OSError:
                pass
        self.transport = None

    def needs_reopen(self, now_s: float) -> bool:
        """True when the link is lost (nothing heard for loss_timeout_s since opening or the
        last message) and the retry interval has passed."""
        if self._last_open_try is not None and now_s - self._last_open_try < self.retry_s:
            return False
        if self.transport is None:
            return True
        heard = self.stats.last_rx_s if self.stats.last_rx_s is not None else self.opened_at_s
        return heard is None or now_s - heard > self.loss_timeout_s

    def alive(self, now_s: float) -> bool:
        return (self.stats.last_rx_s is not None
                and now_s - self.stats.last_rx_s <= self.loss_timeout_s)

    # -- receive -------------------------------------------------------------------------------

    def feed(self, data: bytes, now_s: float) -> list:
        """Parse bytes (one datagram, or a piece of a stream); never raises on garbage."""
        out = []
        if not data:
            return out
        self.stats.rx_bytes += len(data)
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises assorted errors on garbage
            self.stats.bad_packets += 1
            self.mav = self._new_mav_keep_signing()
            return out
        if self.datagrams:
            self._reset_parser()  # a datagram holds whole packets: nothing carries over
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                self.stats.bad_packets += 1
                continue
            self._account(msg, now_s)
            if self.on_bytes is not None:
                self.on_bytes(bytes(msg.get_msgbuf()))
            out.append(msg)
        return out

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = self.dialect.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _new_mav_keep_signing(self):
        mav = self._new_mav()
        mav.signing.timestamp = max(mav.signing.timestamp, self.mav.signing.timestamp)
        return mav

    def _account(self, msg, now_s: float) -> None:
        self.stats.rx_messages += 1
        self.stats.last_rx_s = now_s
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        lost = 0
        if key in self._last_seq:
            lost = (seq - self._last_seq[key] - 1) & 0xFF
            if lost > 128:  # reordered or restarted sender: not loss
                lost = 0
        self._last_seq[key] = seq
        self.stats.rx_lost += lost
        win = self._window
        win.append((now_s, lost))
        self._window_lost += lost
        while win and win[0][0] < now_s - QUALITY_WINDOW_S:
            self._window_lost -= win.popleft()[1]
        self.stats.quality = len(win) / (len(win) + self._window_lost)
        kind = msg.get_type()
        sent = None
        if kind == "TIMESYNC" and msg.tc1 != 0:
            sent = self._timesync_sent.pop(msg.ts1, None)
        elif kind == "COMMAND_ACK" and msg.command == MAV_CMD_REQUEST_MESSAGE:
            sent, self._ping_sent = self._ping_sent, None
        if sent is not None:
            half = (now_s - sent) / 2.0
            lat = self.stats.latency_s
            self.stats.latency_s = half if lat is None else lat + 0.2 * (half - lat)

    def poll(self, now_s: float, max_reads: int = 64) -> list:
        """Everything that arrived, without blocking. A transport error closes it (the caller
        reopens it after retry_s)."""
        out = []
        if self.transport is None:
            return out
        for _ in range(max_reads):
            try:
                data = self.transport.recv(4096)
            except (OSError, ValueError, AttributeError, TypeError) as exc:
                self._lost("read", exc)
                break
            if not data:
                break
            out.extend(self.feed(bytes(data), now_s))
        return out

    # -- send ----------------------------------------------------------------------------------

    def send(self, msg) -> bytes | None:
        """Pack (sign) and write one message; returns the bytes, None when not connected.
        Another MAV_CMD_REQUEST_MESSAGE while the ping is outstanding voids the ping: the two
        COMMAND_ACKs cannot be told apart (neither echoes what was requested), and a lost ping
        answered by the ACK of a request sent later measured a round trip it never had."""
        if (self._ping_sent is not None and msg is not self._ping_msg
                and getattr(msg, "command", None) == MAV_CMD_REQUEST_MESSAGE
                and msg.get_type() == "COMMAND_LONG"):
            self._ping_sent = None
        try:
            buf = msg.pack(self.mav)
        except Exception:  # noqa: BLE001 - a bad field must not take the loop down
            return None
        self.mav.seq = (self.mav.seq + 1) % 256  # as MAVLink.send() does after pack()
        if self.on_bytes is not None:
            self.on_bytes(bytes(buf))
        if self.transport is None:
            return None
        try:
            n = self.transport.write(buf)
        except (OSError, ValueError, AttributeError, TypeError) as exc:
            self._lost("write", exc)
            return None
        if isinstance(n, int) and n < len(buf):   # a full device buffer (or a -1 from pymavlink)
            self.stats.tx_failed += 1
            return None
        self.stats.tx_messages += 1
        return buf

    def send_heartbeat(self) -> bytes | None:
        d = self.dialect
        return self.send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                                     d.MAV_STATE_ACTIVE, 3))

    def send_ping(self, now_s: float) -> bytes | None:
        """Latency probe every firmware answers: COMMAND_LONG REQUEST_MESSAGE(HEARTBEAT); its
        COMMAND_ACK ends the round trip. One outstanding at a time (forgotten after 2 s)."""
        if self._ping_sent is not None and now_s - self._ping_sent < 2.0:
            return None
        self._ping_sent = now_s
        self._ping_msg = self.dialect.MAVLink_command_long_message(
            self.target_sysid, MAV_COMP_ID_AUTOPILOT1, MAV_CMD_REQUEST_MESSAGE, 0, 0.0,
            0, 0, 0, 0, 0, 0)
        return self.send(self._ping_msg)

    def send_timesync(self, now_s: float) -> bytes | None:
        ts1 = time.monotonic_ns()
        self._timesync_sent = {k: v for k, v in self._timesync_sent.items()
                               if now_s - v < 5.0}
        self._timesync_sent[ts1] = now_s
        return self.send(self.dialect.MAVLink_timesync_message(0, ts1))
