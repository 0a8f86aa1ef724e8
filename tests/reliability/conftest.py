"""Helpers for the fault-injection tests (issue 10): the real ground-station GroundStation class
driven in lockstep with the simulator's World by its own schedule (sitl/lockstep.py: its clock is
the World's, its links are World pipes), and byte taps that sit between the two as a pymavlink
proxy would.
"""

from __future__ import annotations

import mavlink_dialect
from groundstation.app import SessionLog
from groundstation.config import sitl_config
from sitl.lockstep import LockstepSession, PipeTransport
from tests.sitl.conftest import FIRMWARE_PROBLEM, needs_firmware  # noqa: E402,F401


class Tap(PipeTransport):
    """A World pipe seen through a proxy: every uplink message is decoded with pymavlink and
    counted by type; `rewrite(msg)` may replace a downlink message (re-packed, valid CRC)."""

    def __init__(self, pipe, rewrite=None):
        super().__init__(pipe)
        self.dialect = mavlink_dialect.load()
        self.up = self.dialect.MAVLink(None)
        self.up.robust_parsing = True
        self.down = self.dialect.MAVLink(None)
        self.down.robust_parsing = True
        self.rewrite = rewrite
        self.sent: dict[str, int] = {}
        self.latest: dict[str, object] = {}    # last downlink message of each type

    def write(self, buf: bytes) -> int:
        for msg in self.up.parse_buffer(bytes(buf)) or []:
            self.sent[msg.get_type()] = self.sent.get(msg.get_type(), 0) + 1
        return super().write(buf)

    def recv(self, n: int | None = None) -> bytes:
        data = super().recv(n)
        if not data:
            return data
        msgs = self.down.parse_buffer(data) or []
        for msg in msgs:
            self.latest[msg.get_type()] = msg
        if self.rewrite is None:
            return data
        out = b""
        for msg in msgs:
            new = self.rewrite(msg)
            if new is None:
                out += bytes(msg.get_msgbuf())
            else:                      # re-pack as the blimp would have sent it
                m = self.dialect.MAVLink(None, srcSystem=msg.get_srcSystem(),
                                         srcComponent=msg.get_srcComponent())
                m.seq = msg.get_seq()
                out += bytes(new.pack(m))
        return out


def lockstep_gs(world, n: int, rewrite: dict | None = None, log_dir=None, **options):
    """The real GroundStation over the World's radio pipes, each seen through a Tap, clocked by
    the World (sitl/lockstep.py; `options` go to LockstepSession). Returns (session, taps by
    sysid); session.run(seconds) flies it, session.gs is the ground station."""
    cfg = sitl_config(n)
    rewrite = rewrite or {}
    taps = {}

    def tap(pipe, sysid):
        taps[sysid] = Tap(pipe, rewrite.get(sysid))
        return taps[sysid]

    log = SessionLog(log_dir) if log_dir is not None else None
    options.setdefault("cameras", False)
    return LockstepSession(world, cfg, transport=tap, log=log, **options), taps
