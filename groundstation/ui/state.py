"""What the page shows, as one JSON-ready dict built from the running ground station: leader,
pending switch, alerts, roles, tracks, detections, setpoints, telemetry, links and, in simulation,
the ground truth. Also the top view's estimated formation (the swarm layout, in the leader's
frame: groundstation/layout.py) and the event log (switches, alerts, failsafes, arming),
found by comparing successive looks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import mavlink_dialect
from groundstation.api import StationView
from groundstation.app import Pipeline
from groundstation.control import SetpointMode
from groundstation.layout import LayoutEstimate
from groundstation.swarm import Role
from groundstation.ui.tiles import identity_bgr

# BLIMP_FAILSAFE of the dialect (SETPOINT_TIMEOUT, LINK_LOST, ...): shown as "setpoint timeout"
Failsafe = mavlink_dialect.int_enum("BLIMP_FAILSAFE", "Failsafe", __name__, flag=True)
CAMERA_STALE_S = 1.0


def failsafe_names(bits: int) -> list[str]:
    return [f.name.lower().replace("_", " ") for f in Failsafe if bits & f.value]


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def hex_colour(bgr: tuple[int, int, int]) -> str:
    b, g, r = bgr
    return f"#{r:02x}{g:02x}{b:02x}"


@dataclass
class Extras:
    """What the UI keeps of a blimp's messages beyond what the pipeline uses."""
    battery_v: float | None = None
    load_pct: float | None = None
    heartbeat_s: float | None = None


# -- the estimated formation of the top view ---------------------------------------------------

TOP_VIEW_SIGMA_M = 1.0     # a blimp placed less surely than this is listed as not placed


def top_view(layout: LayoutEstimate | None) -> dict[int, dict]:
    """The top view from the swarm layout (groundstation/layout.py, DESIGN.md contract 8): each
    placed blimp in the leader's frame, n ahead of the leader's nose and e to its right [m], yaw
    its heading relative to the leader's [rad] (so the leader points up and the picture holds
    still while the formation does), with its 1-sigma position and whether it is observable."""
    if layout is None:
        return {}
    out = {}
    for s, b in layout.blimps.items():
        if s != layout.leader and not (b.placed and b.position_sigma_m < TOP_VIEW_SIGMA_M):
            continue
        out[s] = {"n": _r(b.x_m), "e": _r(b.y_m), "yaw": _r(b.heading_rad),
                  "via": "leader" if s == layout.leader else "layout",
                  "observable": bool(b.observable), "sigma_m": _r(b.position_sigma_m)}
    return out


# -- the event log -------------------------------------------------------------------------------

@dataclass
class EventLog:
    """Numbered events; the page asks for those after the last number it has."""
    limit: int = 500
    items: deque = field(default_factory=deque)
    next_id: int = 1

    def add(self, t_s: float, kind: str, text: str, sysid: int = 0) -> dict:
        ev = {"id": self.next_id, "t_s": round(t_s, 2), "kind": kind, "sysid": sysid,
              "text": text}
        self.next_id += 1
        self.items.append(ev)
        while len(self.items) > self.limit:
            self.items.popleft()
        return ev

    def since(self, last_id: int) -> list[dict]:
        return [e for e in self.items if e["id"] > last_id]


class Watcher:
    """Turns the pipeline's typed events (groundstation/events.py) into the page's event log,
    and differences between successive looks at the telemetry (failsafes, arming) and the
    switch assistant's proposal into more events."""

    def __init__(self, log: EventLog):
        self.log = log
        self.last_event = 0
        self.failsafe: dict[int, int] = {}
        self.armed: dict[int, bool] = {}
        self.proposal: str | None = None

    def look(self, pipeline: Pipeline, now: float, blimps: list[dict]) -> None:
        for number, ev in pipeline.events.since(self.last_event):
            self.last_event = number
            if ev.ui_kind is not None:
                self.log.add(ev.t_s, ev.ui_kind, ev.text(), ev.sysid)
        proposal = pipeline.assistant.proposal
        text = proposal.text if proposal is not None else None
        if text and text != self.proposal:
            self.log.add(now, "assistant", text)
        self.proposal = text
        for b in blimps:
            s = b["sysid"]
            tel = b["telemetry"]
            if tel is not None:
                bits = tel["failsafe_bits"]
                if bits != self.failsafe.get(s, 0):
                    names = ", ".join(failsafe_names(bits)) or "none"
                    self.log.add(now, "failsafe", f"blimp {s} failsafe: {names}", s)
                self.failsafe[s] = bits
                if tel["armed"] != self.armed.get(s, False):
                    word = "armed" if tel["armed"] else "disarmed"
                    self.log.add(now, "arming", f"blimp {s} {word}", s)
                self.armed[s] = tel["armed"]


# -- the state ---------------------------------------------------------------------------------

class StateBuilder:
    """`build(now)`: the page's state of the ground station gs at time now (gs.now())."""

    def __init__(self, gs: StationView, extras: dict[int, Extras], truth: Any = None):
        self.gs = gs
        self.extras = extras
        self.truth = truth
        cfg = gs.cfg
        self.colours = {b.sysid: hex_colour(identity_bgr(b.identity.hue_range))
                        for b in cfg.blimps}
        self._fps: dict[int, tuple[int, float, float]] = {}   # frames, t, fps

    def hello(self) -> dict:
        return {"order": list(self.gs.cfg.order), "colours": self.colours,
                "source": self.gs.cfg.source, "truth": self.truth is not None}

    def _camera(self, sysid: int, now: float) -> dict:
        st = self.gs.pipeline.status[sysid]
        frames, t0, fps = self._fps.get(sysid, (st.frames, now, 0.0))
        if now - t0 >= 1.0:
            fps = (st.frames - frames) / (now - t0)
            frames, t0 = st.frames, now
        self._fps[sysid] = (frames, t0, fps)
        age = None if st.last_frame_s is None else now - st.last_frame_s
        cam = self.gs.cameras.get(sysid)
        return {"frames": st.frames, "fps": round(fps, 1), "age_s": _r(age, 2),
                "live": age is not None and age < CAMERA_STALE_S,
                "opened": bool(cam.opened) if cam is not None else True}

    def _blimp(self, sysid: int, now: float, tracks: dict) -> dict:
        gs, p = self.gs, self.gs.pipeline
        st = p.status[sysid]
        swarm = p.swarm
        role = swarm.role(sysid)
        tel = st.telemetry
        telemetry = None
        if tel is not None:
            telemetry = {
                "age_s": _r(now - tel.t_s, 2), "height_m": _r(tel.height_m),
                "climb_rate_m_s": _r(tel.climb_rate_m_s), "roll_rad": _r(tel.roll_rad),
                "pitch_rad": _r(tel.pitch_rad), "yaw_rad": _r(tel.yaw_rad),
                "yaw_rate_rad_s": _r(tel.yaw_rate_rad_s), "armed": bool(tel.armed),
                "mode": _mode_name(tel.mode), "failsafe_bits": int(tel.failsafe),
                "failsafe": failsafe_names(int(tel.failsafe)),
                "rotor": [_r(v) for v in tel.rotor]}
        link = gs.links.get(sysid)
        ex = self.extras.get(sysid, Extras())
        if link is not None:
            stats = link.stats
            latency = stats.latency_s
            link_d = {"connected": bool(stats.connected), "alive": bool(link.alive(now)),
                      "quality": _r(stats.quality), "latency_ms": _r(
                          None if latency is None else latency * 1000.0, 1),
                      "rx": stats.rx_messages, "lost": stats.rx_lost,
                      "age_s": _r(None if stats.last_rx_s is None else now - stats.last_rx_s, 2),
                      "url": link.url,
                      # its loops steer on the track predicted past the latency (delay.py)
                      "predicted": gs.pipeline.compensates(sysid)}
        else:
            link_d = {"connected": False, "alive": False, "quality": None, "latency_ms": None,
                      "rx": 0, "lost": 0, "age_s": None, "url": "", "predicted": False}
        dets = []
        for d in st.last_detections:
            est = tracks.get((sysid, d.sysid))
            dets.append({"sysid": d.sysid, "bbox": [int(v) for v in d.bbox_px],
                         "clipped": bool(d.clipped), "method": d.method,
                         "distance_m": _r(est.distance_m) if est else None,
                         "bearing_rad": _r(est.bearing_rad) if est else None})
        target = swarm.follows(sysid)
        est = tracks.get((sysid, target)) if target else None
        sp = st.setpoint
        since = swarm.search_since(sysid)
        return {
            "sysid": sysid, "colour": self.colours[sysid], "role": role.name.lower(),
            "follows": target, "leader": role is Role.LEADER,
            "pending": swarm.pending == sysid,
            # formation.py: "slot" / "separating" from the layout, "fallback" without it
            "slot_mode": st.slot_mode or None,
            "look_round": role is Role.LEADER and p.look_round.phase == "turning",
            "search_s": None if since is None else _r(max(0.0, now - since), 1),
            "track": None if est is None else {
                "distance_m": _r(est.distance_m), "bearing_rad": _r(est.bearing_rad),
                "valid": bool(est.valid), "seen": bool(est.seen), "age_s": _r(est.age_s, 2)},
            "telemetry": telemetry, "battery_v": _r(ex.battery_v, 2), "link": link_d,
            "camera": self._camera(sysid, now), "detections": dets,
            "setpoint": None if sp is None else {
                "mode": _mode_name(int(sp.mode)), "force_x_n": _r(sp.force_x_n, 4),
                "force_z_n": _r(sp.force_z_n, 4), "torque_z_nm": _r(sp.torque_z_nm, 4),
                "pitch_rad": _r(sp.pitch_rad), "height_m": _r(sp.height_m)},
        }

    def tracks(self, now: float) -> dict:
        p = self.gs.pipeline
        out = {}
        for o in self.gs.cfg.order:
            for t in self.gs.cfg.order:
                if o != t:
                    est = p.estimate(o, t, now)
                    if est is not None and est.valid:
                        out[(o, t)] = est
        return out

    def build(self, now: float) -> dict:
        gs, p = self.gs, self.gs.pipeline
        swarm = p.swarm
        order = gs.cfg.order
        tracks = self.tracks(now)
        blimps = [self._blimp(s, now, tracks) for s in order]
        estimated = top_view(p.layout_at(now))
        truth, room = None, None
        if self.truth is not None:
            poses = self.truth.poll()
            truth = {str(s): {"n": _r(q.north_m), "e": _r(q.east_m), "h": _r(q.height_m),
                              "yaw": _r(q.yaw_rad), "t_s": _r(q.time_us * 1e-6, 2)}
                     for s, q in poses.items()}
            dims = getattr(self.truth, "room", None)
            if dims is not None:
                room = {"n": _r(dims[0]), "e": _r(dims[1])}
        proposal = p.assistant.proposal
        cmd = p.last_command
        return {
            "type": "state", "t_s": round(now, 3), "leader": swarm.leader,
            "pending": swarm.pending, "order": list(order),
            "alerts": [{"kind": a.kind.value, "sysid": a.sysid, "text": a.text,
                        "since_s": _r(a.since_s, 2)} for a in p.alerts(now)],
            "proposal": None if proposal is None else {
                "new_leader": proposal.new_leader, "side": proposal.side.value,
                "text": proposal.text},
            "command": {"forward": _r(cmd.forward), "vertical": _r(cmd.vertical),
                        "yaw": _r(cmd.yaw)},
            "blimps": blimps, "estimated": {str(k): v for k, v in estimated.items()},
            "truth": truth, "truth_room": room,
        }


def _mode_name(mode: int) -> str:
    try:
        return SetpointMode(mode).name
    except ValueError:
        return str(mode)
