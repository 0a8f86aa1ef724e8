"""`blimp-log summary` (issue 9): one pass over a tlog, constant memory per system and parameter.
Systems (HEARTBEAT type and autopilot), duration, message counts and rates per system, link gaps,
failsafe events (BLIMP_STATE.failsafe bit transitions, "failsafe ..." STATUSTEXTs), leader switches
and alerts (BLIMP_SWARM_ROLE epoch/leader/pending changes, warnings), parameters whose value
changed.
Times are seconds since the log's first record; a rate is count / the system's span in the log.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from tools.blimp_log.reader import ReadReport, Record

GAP_S = 1.0
WARNING = 4          # MAV_SEVERITY_WARNING: this or more severe (lower) is an alert


@dataclass
class SystemSummary:
    sysid: int
    first_s: float
    last_s: float
    heartbeats: dict[int, tuple[str, str]] = field(default_factory=dict)  # compid -> (type, ap)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def span_s(self) -> float:
        return self.last_s - self.first_s

    def rates_hz(self) -> dict[str, float | None]:
        span = self.span_s
        return {k: (v / span if span > 0 else None) for k, v in self.counts.items()}


@dataclass
class Gap:
    sysid: int
    start_s: float       # time of the last message before the silence
    length_s: float


@dataclass
class FailsafeEvent:
    t_s: float
    sysid: int
    source: str          # "BLIMP_STATE" (a bit changed) or "STATUSTEXT"
    flag: str            # BLIMP_FAILSAFE entry name, or the text
    on: bool | None      # raised / cleared (None for a text that says neither)


@dataclass
class RoleEvent:
    t_s: float
    sysid: int           # the sender of BLIMP_SWARM_ROLE
    epoch: int
    leader_from: int | None   # None at the first message
    leader_to: int


@dataclass
class Alert:
    t_s: float
    sysid: int
    kind: str            # "leader switch pending", "leader switch abandoned", "statustext"
    detail: str


@dataclass
class ParamChange:
    t_s: float
    sysid: int
    name: str
    old: float
    new: float


class Summary:
    """Feed records with add(); result() gives a JSON-ready dict."""

    def __init__(self, dialect: Any, gap_s: float = GAP_S):
        self.d = dialect
        self.gap_s = gap_s
        self.t0_us: int | None = None
        self.t_end_us: int | None = None
        self.systems: dict[int, SystemSummary] = {}
        self.gaps: list[Gap] = []
        self.failsafe: list[FailsafeEvent] = []
        self.texts: list[dict] = []
        self.roles: list[RoleEvent] = []
        self.alerts: list[Alert] = []
        self.params: list[ParamChange] = []
        self._last_us: dict[int, int] = {}
        self._fs_bits: dict[int, int] = {}
        self._role: dict[int, tuple[int, int, int]] = {}    # sysid -> (epoch, leader, pending)
        self._param: dict[tuple[int, str], float] = {}
        self._unknown = 0
        self._handlers = {
            "HEARTBEAT": self._heartbeat, "BLIMP_STATE": self._state,
            "STATUSTEXT": self._statustext, "BLIMP_SWARM_ROLE": self._swarm_role,
            "PARAM_VALUE": self._param_value,
        }

    def _enum(self, enum: str, value: int) -> str:
        entry = self.d.enums.get(enum, {}).get(value)
        return entry.name if entry is not None else str(value)

    def add(self, rec: Record) -> None:
        msg = rec.msg
        name = msg.get_type()
        if self.t0_us is None:
            self.t0_us = rec.t_us
        self.t_end_us = rec.t_us if self.t_end_us is None else max(self.t_end_us, rec.t_us)
        t_s = (rec.t_us - self.t0_us) / 1e6
        if msg.get_msgId() < 0:         # MAVLink_unknown: no header decoded, no system to count
            self._unknown += 1
            return
        sysid = msg.get_srcSystem()
        sys_ = self.systems.get(sysid)
        if sys_ is None:
            sys_ = self.systems[sysid] = SystemSummary(sysid, t_s, t_s)
        last = self._last_us.get(sysid)
        if last is not None and (rec.t_us - last) / 1e6 > self.gap_s:
            self.gaps.append(Gap(sysid, (last - self.t0_us) / 1e6, (rec.t_us - last) / 1e6))
        self._last_us[sysid] = rec.t_us if last is None else max(last, rec.t_us)
        sys_.last_s = max(sys_.last_s, t_s)
        sys_.counts[name] = sys_.counts.get(name, 0) + 1
        handler = self._handlers.get(name)
        if handler is not None:
            handler(t_s, sysid, msg)

    def _heartbeat(self, t_s: float, sysid: int, msg: Any) -> None:
        self.systems[sysid].heartbeats[msg.get_srcComponent()] = (
            self._enum("MAV_TYPE", msg.type), self._enum("MAV_AUTOPILOT", msg.autopilot))

    def _state(self, t_s: float, sysid: int, msg: Any) -> None:
        before = self._fs_bits.get(sysid, 0)
        changed = before ^ msg.failsafe
        bit = 1
        while changed >= bit:
            if changed & bit:
                self.failsafe.append(FailsafeEvent(t_s, sysid, "BLIMP_STATE",
                                                   self._enum("BLIMP_FAILSAFE", bit),
                                                   bool(msg.failsafe & bit)))
            bit <<= 1
        self._fs_bits[sysid] = msg.failsafe

    def _statustext(self, t_s: float, sysid: int, msg: Any) -> None:
        text = msg.text
        self.texts.append({"t_s": t_s, "sysid": sysid,
                           "severity": self._enum("MAV_SEVERITY", msg.severity), "text": text})
        if text.startswith("failsafe"):
            on = True if text.startswith("failsafe on") else (
                False if text.startswith("failsafe off") else None)
            self.failsafe.append(FailsafeEvent(t_s, sysid, "STATUSTEXT", text, on))
        elif msg.severity <= WARNING:
            self.alerts.append(Alert(t_s, sysid, "statustext", text))

    def _swarm_role(self, t_s: float, sysid: int, msg: Any) -> None:
        now = (msg.epoch, msg.leader_sysid, msg.pending_leader_sysid)
        before = self._role.get(sysid)
        self._role[sysid] = now
        if before is None or before[:2] != now[:2]:
            self.roles.append(RoleEvent(t_s, sysid, msg.epoch,
                                        None if before is None else before[1], now[1]))
        pending_before = 0 if before is None else before[2]
        if now[2] != pending_before:
            if now[2]:
                self.alerts.append(Alert(t_s, sysid, "leader switch pending",
                                         f"to {now[2]}: waiting for mutual visibility"))
            elif now[1] != pending_before:
                self.alerts.append(Alert(t_s, sysid, "leader switch abandoned",
                                         f"to {pending_before}"))

    def _param_value(self, t_s: float, sysid: int, msg: Any) -> None:
        key = (sysid, msg.param_id)
        value = msg.param_value
        old = self._param.get(key)
        if old is not None and not (old == value or (math.isnan(old) and math.isnan(value))):
            self.params.append(ParamChange(t_s, sysid, msg.param_id, old, value))
        self._param[key] = value

    def result(self, report: ReadReport) -> dict:
        duration = 0.0 if self.t0_us is None else (self.t_end_us - self.t0_us) / 1e6
        systems = []
        for sysid in sorted(self.systems):
            s = self.systems[sysid]
            systems.append({
                "sysid": sysid,
                "components": {str(c): {"type": t, "autopilot": a}
                               for c, (t, a) in sorted(s.heartbeats.items())},
                "first_s": s.first_s, "last_s": s.last_s,
                "messages": sum(s.counts.values()),
                "counts": dict(sorted(s.counts.items())),
                "rates_hz": dict(sorted(s.rates_hz().items())),
            })
        return {
            "file": {"path": report.path, "size_bytes": report.size_bytes,
                     "records": report.records, "bad_frames": report.bad_frames,
                     "unknown_ids": {str(k): v for k, v in sorted(report.unknown_ids.items())},
                     "damage": report.damage, "damage_offset": report.damage_offset,
                     "damage_detail": report.damage_detail},
            "start_us": self.t0_us, "duration_s": duration,
            "systems": systems,
            "gap_threshold_s": self.gap_s,
            "gaps": [asdict(g) for g in self.gaps],
            "failsafe": [asdict(e) for e in self.failsafe],
            "statustexts": self.texts,
            "leader": [asdict(e) for e in self.roles],
            "alerts": [asdict(a) for a in self.alerts],
            "params_changed": [asdict(p) for p in self.params],
        }


def format_text(s: dict) -> str:
    """The human-readable summary."""
    from datetime import UTC, datetime

    out = []
    f = s["file"]
    out.append(f"file      {f['path']}  ({f['size_bytes']} bytes, {f['records']} messages)")
    if s["start_us"] is not None:
        start = datetime.fromtimestamp(s["start_us"] / 1e6, UTC).isoformat(timespec="milliseconds")
        out.append(f"start     {start}")
    out.append(f"duration  {s['duration_s']:.3f} s")
    if f["bad_frames"]:
        out.append(f"bad frames (CRC or length): {f['bad_frames']}")
    if f["unknown_ids"]:
        ids = ", ".join(f"{k} x{v}" for k, v in f["unknown_ids"].items())
        out.append(f"unknown message ids (not in the dialect): {ids}")
    out.append("")
    out.append("systems")
    for sy in s["systems"]:
        comps = "; ".join(f"comp {c}: {v['type']} / {v['autopilot']}"
                          for c, v in sy["components"].items()) or "no HEARTBEAT"
        out.append(f"  sysid {sy['sysid']:3d}  {comps}  {sy['messages']} messages, "
                   f"{sy['first_s']:.3f} - {sy['last_s']:.3f} s")
        for name, n in sy["counts"].items():
            rate = sy["rates_hz"][name]
            out.append(f"      {name:28s} {n:8d}  " + (f"{rate:8.2f} Hz" if rate else "       -"))
    sections = [
        ("link gaps", s["gaps"], lambda g: f"sysid {g['sysid']}: silent from {g['start_s']:.3f} s "
                                           f"for {g['length_s']:.3f} s"),
        ("failsafe events", s["failsafe"], lambda e: f"{e['t_s']:9.3f} s  sysid {e['sysid']}  "
         f"{e['source']}: {e['flag']}" + ("" if e["on"] is None or e["source"] == "STATUSTEXT"
                                          else (" on" if e["on"] else " off"))),
        ("leader", s["leader"], lambda e: f"{e['t_s']:9.3f} s  epoch {e['epoch']}: leader "
         + (f"{e['leader_to']}" if e["leader_from"] is None
            else f"{e['leader_from']} -> {e['leader_to']}") + f"  (from sysid {e['sysid']})"),
        ("alerts", s["alerts"], lambda a: f"{a['t_s']:9.3f} s  sysid {a['sysid']}  {a['kind']}: "
                                          f"{a['detail']}"),
        ("parameters changed", s["params_changed"], lambda p: f"{p['t_s']:9.3f} s  sysid "
         f"{p['sysid']}  {p['name']}: {p['old']:g} -> {p['new']:g}"),
        ("status texts", s["statustexts"], lambda t: f"{t['t_s']:9.3f} s  sysid {t['sysid']}  "
                                                     f"{t['severity']}: {t['text']}"),
    ]
    for title, items, fmt in sections:
        out.append("")
        out.append(f"{title} ({len(items)})" + ("" if title != "link gaps"
                                                 else f", threshold {s['gap_threshold_s']:g} s"))
        out.extend("  " + fmt(x) for x in items)
    return "\n".join(out) + "\n"
