"""Helpers for the fault-injection tests (issue 10): the real ground-station GroundStation class
driven in lockstep with the simulator's World (its clock is the World's, its links are World
pipes), and byte taps that sit between the two as a pymavlink proxy would.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import mavlink_dialect  # noqa: E402
from groundstation.app import GroundStation  # noqa: E402
from groundstation.config import sitl_config  # noqa: E402
from groundstation.link import Link  # noqa: E402
from groundstation.lockstep import PipeTransport  # noqa: E402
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


def lockstep_gs(world, n: int, rewrite: dict | None = None, log_dir=None):
    """A real GroundStation over the World's radio pipes, clocked by the World. Returns (gs,
    taps by sysid)."""
    cfg = sitl_config(n)
    rewrite = rewrite or {}
    taps, links = {}, {}
    for b in cfg.blimps:
        tap = Tap(world.link(b.sysid), rewrite.get(b.sysid))
        link = Link(f"world:{b.sysid}", b.sysid, cfg.gcs_sysid, cfg.signing_key)
        link.transport = tap
        link.opened_at_s = 0.0
        link.stats.connected = True
        taps[b.sysid], links[b.sysid] = tap, link
    gs = GroundStation(cfg, links=links, cameras={}, log_dir=log_dir,
                       clock=lambda: world.time_us * 1e-6)
    if gs.log is not None:
        for link in links.values():
            link.on_bytes = gs.log.packet
    return gs, taps


def run_gs(world, gs, seconds: float, tick_s: float = 0.01, arm: bool = True) -> None:
    """What GroundStation's tasks do, in lockstep: poll links each tick, control at the
    configured rate, heartbeat + version request + arm each second."""
    end = world.time_us + int(seconds * 1e6)
    period = 1.0 / gs.cfg.formation.control_rate_hz
    next_ctl = next_hb = gs.now()
    while world.time_us < end:
        world.step(tick_s)
        now = gs.now()
        for sysid, link in gs.links.items():
            for msg in link.poll(now):
                gs._on_message(sysid, msg, now)
        if now >= next_ctl:
            gs.control_once(now)
            next_ctl += period
        if now >= next_hb:
            for sysid, link in gs.links.items():
                if sysid not in gs.compat:
                    gs.request_version(sysid)
                link.send_heartbeat()
                if arm:
                    gs.send_arm(sysid, True)
            next_hb += 1.0
