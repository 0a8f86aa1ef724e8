"""A ground station on the host board's serial ports, for the link and parameter tests: pymavlink
(our dialect) encodes what it sends, signed or not; the bytes go in through host_serial_inject, the
firmware runs (fw_step, or link_update alone before the main loop existed), and what it sent comes
back through host_serial_take, parsed by pymavlink. Time is simulated: `step()` advances it.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

RADIO, WIRED = 0, 1
SLOT_PARAMS, SLOT_SIGNING = 0, 1
GCS_SYSID, GCS_COMPID = 255, 190
# 10 us units since 2015-01-01 (the MAVLink signing epoch): about 2026.
TS_2026 = 12 * 365 * 24 * 3600 * 100_000
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
HOST_SERIAL_BUF = 8192

STATS_FIELDS = [
    "rx_packets",
    "rx_bad_crc",
    "rx_bad_signature",
    "rx_unsigned",
    "rx_replay",
    "rx_refused",
    "setpoints",
    "commands",
    "param_sets_ok",
    "param_sets_refused",
    "signing_setups",
    "signing_refused",
    "tx_packets",
    "tx_dropped",
    "params_saved",
    "signing_saved",
]


class LinkStats(ctypes.Structure):
    """Mirror of link_stats_t (firmware/modules/link.h): every field a uint32_t."""

    _fields_ = [(name, ctypes.c_uint32) for name in STATS_FIELDS]


def bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Declare the C signatures the tests use (idempotent)."""
    u8, u32, u64, sz = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_uint64, ctypes.c_size_t
    sigs = {
        "host_board_reset": ([], None),
        "host_set_time_us": ([u64], None),
        "host_serial_inject": ([u8, ctypes.c_char_p, sz], sz),
        "host_serial_take": ([u8, ctypes.c_char_p, sz], sz),
        "host_reboot_requests": ([], u32),
        "host_storage_raw": ([ctypes.c_int, ctypes.c_char_p, sz], sz),
        "host_storage_corrupt": ([ctypes.c_int, sz, u8], None),
        "host_storage_fail_writes": ([ctypes.c_bool], None),
        "hal_storage_save": ([ctypes.c_int, ctypes.c_char_p, sz], ctypes.c_bool),
        "params_init": ([], None),
        "params_load_result": ([], ctypes.c_int),
        "param_get": ([ctypes.c_int], ctypes.c_float),
        "param_get_i": ([ctypes.c_int], ctypes.c_int32),
        "param_set": ([ctypes.c_int, ctypes.c_float], ctypes.c_bool),
        "param_try_set": ([ctypes.c_int, ctypes.c_float], ctypes.c_int),
        "param_find": ([ctypes.c_char_p], ctypes.c_int),
        "params_generation": ([], u32),
        "params_save": ([], ctypes.c_bool),
        "params_table_hash": ([], u32),
        "params_crc32": ([u32, ctypes.c_char_p, u32], u32),
        "link_init": ([u64], None),
        "link_update": ([u64], None),
        "link_statustext": ([u8, ctypes.c_char_p], None),
        "link_stats": ([], ctypes.POINTER(LinkStats)),
        "link_signing_active": ([], ctypes.c_bool),
        "link_signing_timestamp": ([], u64),
        "link_rx_idle": ([u8], ctypes.c_bool),
        "commander_reset": ([], None),
        "commander_requested_mode": ([], ctypes.c_int),
    }
    for name, (args, res) in sigs.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    for name in ("fw_init", "fw_step"):
        if hasattr(lib, name):
            getattr(lib, name).argtypes, getattr(lib, name).restype = [u64], None
    return lib


def has_main_loop(lib: ctypes.CDLL) -> bool:
    return hasattr(lib, "fw_init") and hasattr(lib, "fw_step")


def gcs(
    dialect,
    key: bytes | None = None,
    timestamp: int = TS_2026,
    sysid: int = GCS_SYSID,
    link_id: int = 1,
):
    """A pymavlink sender; signs every frame when given a key, with the link id the ground
    station uses for blimp 1 (its system id, as groundstation/link.py signs)."""
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=GCS_COMPID)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp
        mav.signing.sign_outgoing = True
    return mav


@dataclass
class Blimp:
    """One host-board firmware instance seen from the ground station."""

    lib: ctypes.CDLL
    dialect: object
    now_us: int = 0
    dt_us: int = 10_000
    rx_key: bytes | None = None  # key to verify the blimp's output with (None: no check)
    parsers: dict = field(default_factory=dict)
    pending: dict = field(default_factory=lambda: {RADIO: bytearray(), WIRED: bytearray()})

    def boot(self, erase: bool = True) -> Blimp:
        """Power on; erase=False keeps the host storage (a reboot)."""
        if erase:
            self.lib.host_board_reset()
            self.now_us = 0
        self.lib.host_set_time_us(self.now_us)
        if has_main_loop(self.lib):
            self.lib.fw_init(self.now_us)
        else:
            self.lib.params_init()
            self.lib.commander_reset()
            self.lib.link_init(self.now_us)
        self.parsers = {}
        self.pending = {RADIO: bytearray(), WIRED: bytearray()}
        return self

    def step(self, seconds: float = 0.0, steps: int | None = None) -> None:
        """Run main-loop iterations of dt_us each: `steps` of them, or enough to cover `seconds`."""
        n = steps if steps is not None else max(1, round(seconds * 1e6 / self.dt_us))
        run = self.lib.fw_step if has_main_loop(self.lib) else self.lib.link_update
        for _ in range(n):
            self.now_us += self.dt_us
            self.lib.host_set_time_us(self.now_us)
            run(self.now_us)
            for port in (RADIO, WIRED):  # as a ground station reads its serial port: all the time
                self.pending[port] += self._drain(port)

    def inject(self, data: bytes, port: int = RADIO) -> None:
        """Bytes from the ground station; runs iterations while the receive buffer is full."""
        while data:
            n = self.lib.host_serial_inject(port, data, len(data))
            data = data[n:]
            if data:
                self.step(steps=1)

    def send(self, msgs, port: int = RADIO, steps: int = 1) -> None:
        """Packed frames (bytes) or a list of them, then `steps` iterations."""
        if isinstance(msgs, (bytes, bytearray)):
            msgs = [msgs]
        self.inject(b"".join(msgs), port)
        self.step(steps=steps)

    def _drain(self, port: int) -> bytes:
        out = bytearray()
        buf = ctypes.create_string_buffer(HOST_SERIAL_BUF)
        while True:
            n = self.lib.host_serial_take(port, buf, HOST_SERIAL_BUF)
            if n == 0:
                return bytes(out)
            out += buf.raw[:n]

    def take(self, port: int = RADIO) -> bytes:
        """Every byte the blimp sent on a port since the last take."""
        out = bytes(self.pending[port]) + self._drain(port)
        self.pending[port] = bytearray()
        return out

    def parser(self, port: int):
        if port not in self.parsers:
            mav = self.dialect.MAVLink(None)
            mav.robust_parsing = True
            self.parsers[port] = mav
        mav = self.parsers[port]
        if self.rx_key is not None:
            mav.signing.secret_key = self.rx_key
            mav.signing.allow_unsigned_callback = None
        else:
            mav.signing.secret_key = None
        return mav

    def parse(self, data: bytes, port: int = RADIO) -> list:
        msgs = self.parser(port).parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def recv(self, port: int = RADIO) -> list:
        """Every message the blimp sent on a port since the last call, parsed by pymavlink."""
        return self.parse(self.take(port), port)

    def stats(self) -> LinkStats:
        return LinkStats.from_buffer_copy(self.lib.link_stats().contents)

    def param_id(self, name: str) -> int:
        return self.lib.param_find(name.encode())


def of_type(msgs: list, name: str) -> list:
    return [m for m in msgs if m.get_type() == name]


def texts(msgs: list) -> list[str]:
    return [m.text for m in of_type(msgs, "STATUSTEXT")]


def setpoint(
    dialect,
    mav,
    target: int = 1,
    mode: int | None = None,
    force_x_n: float = 0.1,
    force_z_n: float = -0.05,
    torque_z_nm: float = 0.01,
    pitch_rad: float = 0.0,
    height_m: float = 1.5,
    seq: int = 0,
) -> bytes:
    mode = dialect.BLIMP_SETPOINT_MODE_OPERATOR if mode is None else mode
    return mav.blimp_setpoint_encode(
        1000, target, 1, mode, force_x_n, force_z_n, torque_z_nm, pitch_rad, height_m, seq
    ).pack(mav)


def command(
    dialect,
    mav,
    cmd: int,
    p1: float = 0.0,
    p2: float = 0.0,
    target: int = 1,
    params: tuple = (0.0, 0.0, 0.0, 0.0, 0.0),
) -> bytes:
    return mav.command_long_encode(target, 1, cmd, 0, p1, p2, *params).pack(mav)


def param_set(mav, name: str, value: float, ptype: int, target: int = 1) -> bytes:
    return mav.param_set_encode(target, 1, name.encode(), value, ptype).pack(mav)


def setup_signing(mav, key: bytes, timestamp: int = TS_2026, target: int = 1) -> bytes:
    return mav.setup_signing_encode(target, 1, list(key), timestamp).pack(mav)


def heartbeat(dialect, mav) -> bytes:
    return mav.heartbeat_encode(
        dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0, dialect.MAV_STATE_ACTIVE
    ).pack(mav)


def signature_timestamp(frame: bytes) -> int:
    """The 48-bit signing timestamp of a signed MAVLink 2 frame (its last 13 bytes: link id,
    timestamp, signature)."""
    return int.from_bytes(frame[-12:-6], "little")
