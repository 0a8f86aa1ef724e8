"""The radio's dead time in the follower loops (issue 15). A follower's setpoint is made from a
camera frame of some age and lands on the blimp one uplink latency later, so its loops would act
on a bearing and a range that are out of date by the frame's age plus that latency: 300 ms of it
cost them their phase margin. `OwnMotion` predicts what the blimp itself does over that span,
from the setpoints the ground station has sent it (each acting one uplink latency after it was
sent) and its last gyro yaw rate (measured one downlink latency before it arrived), through a
model of the airframe:

    J r' = tau - (c0 + c1 |u| + c2 |r|) r    yaw rate r: inertia with added inertia, hull
                                              damping, the fins' (grows with speed), drag
    M u' = F - (k1 + k2 |u|) u                forward speed u (for the fins' damping)
    tau, F follow their commands through the rotors' first-order lag

The loops then steer on the track predicted to the moment their setpoint lands (Pipeline
._predicted): over h = that moment less the track's time, bearing psi + psi' h - (own turn) and
range d + d' h - (own advance beyond its speed now), closing speed less the own speed change.
psi' and d' are the track's rates (the observer's own rotation is the filter's input, so psi'
is the target's apparent motion). Pure, time passed in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Any

STEP_S = 0.01          # the model's integration step (the firmware's and the World's tick)
HORIZON_MAX_S = 1.5    # never predicted further than this (a stale link is not a model)


@dataclass(frozen=True)
class AirframeModel:
    """The airframe as the predictor sees it: the [gains] numbers of the same names
    (config.Gains; docs/groundstation.md "A lossy, slow radio")."""
    yaw_inertia_kg_m2: float
    yaw_damping_nm_s: float
    yaw_fin_damping_nm_s2: float      # per m/s of forward speed, N.m per rad/s
    yaw_drag_nm_s2: float             # quadratic: N.m per (rad/s)^2
    surge_mass_kg: float
    surge_drag_n_per_m_s: float
    surge_drag_n_s2_per_m2: float
    rotor_time_constant_s: float      # the thrust follows its command with this lag


def airframe_model(gains: Any) -> AirframeModel:
    """The [gains] numbers (config.Gains) as the predictor's model."""
    return AirframeModel(*(getattr(gains, f.name) for f in fields(AirframeModel)))


@dataclass(frozen=True)
class Motion:
    """What the model says a blimp does over [t0, t1]."""
    turned_rad: float          # its own yaw change
    rate_rad_s: float          # its yaw rate at t1
    advance_m: float           # how much farther it goes than at its speed at t0
    speed_change_m_s: float    # its forward speed at t1 less that at t0


@dataclass(frozen=True)
class _Surge:
    """The forward speed and the rotors' outputs at time t_s, with the setpoints up to
    absolute index `used` taken (those sent before it, at an uplink latency up_s)."""
    up_s: float
    t_s: float
    u: float
    torque: float
    force: float
    tq: float
    fx: float
    used: int


class OwnMotion:
    """One blimp's sent setpoints and gyro yaw rate -> what it does over an interval."""

    def __init__(self, model: AirframeModel):
        self.model = model
        self.sent: deque[tuple[float, float, float]] = deque()   # (t_s, torque, force)
        self.first = 0                       # absolute index of sent[0]
        self.rate: tuple[float, float] | None = None             # (t_s received, r)
        # per caller (the tracker's frames, the loops' steps): where its last yaw run began, so
        # that each caller's numbers depend on its own calls only (a replay makes the frames'
        # calls alone, and must get their numbers to the bit)
        self._surge: dict[str, _Surge] = {}

    def on_setpoint(self, t_s: float, torque_nm: float, force_n: float) -> None:
        if not (math.isfinite(torque_nm) and math.isfinite(force_n)):
            torque_nm = force_n = 0.0
        self.sent.append((t_s, torque_nm, force_n))
        while len(self.sent) > 2 and self.sent[1][0] < t_s - 2.0 * HORIZON_MAX_S:
            self.sent.popleft()
            self.first += 1
        for caller, cp in list(self._surge.items()):
            if cp.used < self.first:
                del self._surge[caller]

    def on_yaw_rate(self, t_s: float, rate_rad_s: float) -> None:
        if math.isfinite(rate_rad_s):
            self.rate = (t_s, rate_rad_s)

    def motion(self, t0_s: float, t1_s: float, up_s: float, down_s: float,
               caller: str = "") -> Motion | None:
        """What the blimp does from t0_s to t1_s: the model run from its last yaw rate (taken
        as measured down_s before it arrived, and as its rate before that too) with each
        setpoint acting up_s after it was sent; its forward speed run from rest over the
        record (HORIZON_MAX_S x 2 of it: drag forgets the start), resumed from where caller's
        last call began its yaw run when that is no later and the latency the same. None without
        a yaw rate, or where the span is not a short one just ahead of them."""
        if self.rate is None or not t0_s <= t1_s:
            return None
        t_rx, r = self.rate
        start = min(t_rx - down_s, t0_s)
        if t1_s - start > 2.0 * HORIZON_MAX_S or t1_s - t0_s > HORIZON_MAX_S:
            return None
        m = self.model
        sent, first = self.sent, self.first
        n = first + len(sent)
        lag = min(STEP_S / max(m.rotor_time_constant_s, STEP_S), 1.0)
        cp = self._surge.get(caller)
        if cp is not None and cp.up_s == up_s and cp.t_s <= start + 1e-9:
            t, u, torque, force, tq, fx, i = (cp.t_s, cp.u, cp.torque, cp.force, cp.tq, cp.fx,
                                              cp.used)
        else:
            t = min(sent[0][0] + up_s, start) if sent else start
            u = torque = force = tq = fx = 0.0   # tq, fx: the rotors' (first-order lag)
            i = first
        turned = advance = 0.0
        u0: float | None = None
        saved = False
        while t < t1_s - 1e-9:
            while i < n and sent[i - first][0] + up_s <= t + 1e-9:
                _, torque, force = sent[i - first]
                i += 1
            if t >= start - 1e-9:
                if not saved:
                    self._surge[caller] = _Surge(up_s, t, u, torque, force, tq, fx, i)
                    saved = True
                lo, hi = max(t, t0_s), min(t + STEP_S, t1_s)
                if hi > lo:
                    turned += r * (hi - lo)
                    if u0 is None:
                        u0 = u
                    advance += (u - u0) * (hi - lo)
                damping = (m.yaw_damping_nm_s + m.yaw_fin_damping_nm_s2 * abs(u)
                           + m.yaw_drag_nm_s2 * abs(r))
                r += (tq - damping * r) / m.yaw_inertia_kg_m2 * STEP_S
            drag = (m.surge_drag_n_per_m_s + m.surge_drag_n_s2_per_m2 * abs(u)) * u
            u += (fx - drag) / m.surge_mass_kg * STEP_S
            tq += (torque - tq) * lag
            fx += (force - fx) * lag
            t += STEP_S
        return Motion(turned, r, advance, u - (u if u0 is None else u0))
