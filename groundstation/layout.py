"""The swarm layout (DESIGN.md contract 8, issue 15 part 1): every blimp's horizontal position,
height and heading in the current leader's frame, with covariances, from what a ground station
receives: every camera's detections of every other blimp (range and bearing, paper eqs 2-3),
each blimp's gyro yaw and altimeter height (BLIMP_STATE) and the frame capture times. One
filterpy extended Kalman filter; pure, time passed in. docs/groundstation.md "The swarm layout".
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import ExtendedKalmanFilter

from groundstation.config import Calibration
from groundstation.estimate import bearing_only, relative_position
from groundstation.vision import BORDER_MARGIN_PX, Detection

NB = 6                     # per blimp: north, east [m], v_north, v_east [m/s], b [rad], b' [rad/s]
UNKNOWN_SIGMA_RAD = 10.0   # a gyro offset nobody has observed (a flag more than a sigma)
UNPLACED_SIGMA_M = 50.0    # a position nobody has observed


def wrap(a: float) -> float:
    """An angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _dir(h: float) -> np.ndarray:
    return np.array([math.cos(h), math.sin(h)])


def _rot(h: float) -> np.ndarray:
    c, s = math.cos(h), math.sin(h)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class LayoutParams:
    accel_sigma_m_s2: float = 0.8          # white acceleration: a turning blimp's v r is 0.5
    offset_walk_rad2_s: float = 1e-5       # gyro-offset random walk ...
    drift_walk_rad2_s3: float = 1e-8       # ... and its rate's (drift 8-9 deg, up to 32, by 40 s)
    drift_sigma_rad_s: float = 0.002       # a gyro drift rate before anything is known of it
    sideslip_sigma_m_s: float = 0.02       # a blimp flies along its nose: velocity across it
    sideslip_rate_hz: float = 20.0         # that pseudo-measurement this often per blimp
    sideslip_heading_rad: float = 0.5      # ... once its heading is known to this
    pixel_sigma_px: float = 0.7            # detector noise on i and l_f (as estimate.py)
    range_sigma_frac: float = 0.03         # eqs 2-3 range error floor (3.5 % worst, tinted)
    bearing_sigma_floor_rad: float = 0.025  # outline centroid vs centre: +-0.02 rad measured
    mutual_window_s: float = 0.1           # two sightings this close in time are simultaneous
    mutual_sigma_rad: float = 0.03         # relative heading of one mutual observation
    heading_known_rad: float = 0.35        # an observer's offset below this: range + bearing
    position_known_m: float = 0.3          # a position below this (1 sigma, worst axis): known
    observable_position_m: float = 0.25    # `observable`: position sigma below this ...
    observable_heading_rad: float = 0.12   # ... and heading sigma below this
    gate_chi2_2dof: float = 13.82          # p = 0.999
    gate_chi2_1dof: float = 10.83          # p = 0.999
    reinit_after: int = 15                 # gated sightings in a row -> restart the target on them
    reinit_keeps_heading: bool = True     # ... an observer re-placed on them (else lost)
    replay_s: float = 1.0                  # a measurement up to this old is applied in time order
    telemetry_extrapolate_s: float = 0.5   # yaw extrapolated this far past the last BLIMP_STATE
    telemetry_stale_s: float = 1.0         # no BLIMP_STATE for longer: height unknown
    height_sigma_m: float = 0.01           # the onboard altitude filter's height


@dataclass(frozen=True)
class BlimpEstimate:
    """One blimp in the leader's frame: x ahead of the leader's nose, y to its right [m],
    heading relative to the leader's [rad]; cov is the 3x3 covariance of (x, y, heading)."""
    sysid: int
    x_m: float
    y_m: float
    heading_rad: float
    height_m: float | None
    cov: np.ndarray
    height_sigma_m: float
    placed: bool            # some measurement has related it to the others
    observable: bool        # position and heading known to the observable_* bounds
    position_sigma_m: float  # worst axis
    heading_sigma_rad: float


@dataclass(frozen=True)
class LayoutEstimate:
    t_s: float
    leader: int
    blimps: dict[int, BlimpEstimate]

    def __getitem__(self, sysid: int) -> BlimpEstimate:
        return self.blimps[sysid]


@dataclass
class _Yaw:
    """One blimp's BLIMP_STATE history: (t, unwrapped gyro yaw, yaw rate, height)."""
    samples: deque = field(default_factory=lambda: deque(maxlen=200))

    def add(self, t_s: float, yaw: float, rate: float, height: float) -> None:
        if self.samples and t_s < self.samples[-1][0]:
            return                                   # a reordered datagram: keep it simple
        if self.samples:
            yaw = self.samples[-1][1] + wrap(yaw - self.samples[-1][1])
        self.samples.append((t_s, yaw, rate, height))

    def yaw_at(self, t_s: float, extrapolate_s: float) -> float | None:
        s = self.samples
        if not s or t_s < s[0][0] - extrapolate_s or t_s > s[-1][0] + extrapolate_s:
            return None
        if t_s >= s[-1][0]:
            return s[-1][1] + s[-1][2] * (t_s - s[-1][0])
        if t_s <= s[0][0]:
            return s[0][1] - s[0][2] * (s[0][0] - t_s)
        k = bisect.bisect_left([q[0] for q in s], t_s)
        (t0, y0, _, _), (t1, y1, _, _) = s[k - 1], s[k]
        return y0 + (y1 - y0) * (t_s - t0) / (t1 - t0) if t1 > t0 else y1


@dataclass(frozen=True)
class _Along:
    """The along-the-nose pseudo-measurement of blimp sysid at t_s (layout._update_along)."""
    t_s: float
    sysid: int


@dataclass(frozen=True)
class _Sighting:
    """One detection as the layout keeps it: observer -> target at capture time t_s."""
    t_s: float
    observer: int
    target: int
    distance_m: float | None   # None: bearing only (a clipped detection)
    bearing_rad: float
    distance_sigma_m: float
    bearing_sigma_rad: float
    # a clipped outline (distance None): 0, bearing_rad is its centre's (bearing_only); +1 / -1,
    # it is the bearing of the outline's right / left edge, the one the frame's left / right
    # border did not cut; half_widths_m: the outline's half width side-on and end-on [m]
    edge: int = 0
    half_widths_m: tuple[float, float] = (0.0, 0.0)


EDGE_WIDTH_SIGMA_M = 0.05   # a clipped outline's half width from the layout's view angle, +-


def clipped_sighting(t_s: float, observer: int, det: Detection, cal: Calibration,
                     sigma_rad: float) -> _Sighting:
    """A detection cut by the frame's border gives a bearing only. The centroid of the part
    inside the frame lies inward of the target's centre, by up to half its width as seen, and
    that bias grows as the target leaves the view (docs/groundstation.md "The swarm layout").
    A whole-envelope silhouette cut by the left or right border only keeps one true edge, the
    inner one: its bearing is the measurement (edge +1: the right edge, -1: the left), the
    centre lying half the outline's width beyond it. Anything else: the centre's bearing."""
    bx, _, bw, _ = det.bbox_px
    left = bx <= BORDER_MARGIN_PX
    right = bx + bw >= cal.image_size_px[0] - BORDER_MARGIN_PX
    if det.method == "silhouette" and det.body_length_m > 0.0 and left != right:
        i_edge = bx + bw if left else bx
        psi = math.atan((i_edge - cal.principal_point_px[0]) / cal.focal_px)
        return _Sighting(t_s, observer, det.sysid, None, psi, math.inf, sigma_rad,
                         1 if left else -1, (det.body_length_m / 2.0, det.reference_m / 2.0))
    return _Sighting(t_s, observer, det.sysid, None, bearing_only(det, cal), math.inf,
                     sigma_rad)


class SwarmLayout:
    """The layout estimator. State, per blimp k in `order`, in the reference blimp's gyro frame
    (the current leader's; origin at its centre): p_k (north, east) relative to the reference,
    v_k its velocity, b_k its gyro-yaw offset (heading h_k = yaw_k + b_k) and b'_k the offset's
    drift rate. The reference's p, b and b' are zero with zero covariance. Feed it with
    on_telemetry / on_detections (capture times); read it with estimate(t_s)."""

    def __init__(self, order: tuple[int, ...], leader: int, calibrations: dict[int, Calibration],
                 camera_ahead_m: dict[int, float], params: LayoutParams | None = None):
        self.order = tuple(order)
        self.index = {s: k for k, s in enumerate(self.order)}
        self.cal = calibrations
        self.ahead = camera_ahead_m
        self.p = params or LayoutParams()
        self.ref = leader if leader in self.index else self.order[0]
        n = NB * len(self.order)
        self.ekf = ExtendedKalmanFilter(dim_x=n, dim_z=2)
        self._transitions: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}   # (dt, ref)
        self._plans: dict[int, tuple] = {}          # ref -> _transition_plan()
        self.ekf.x = np.zeros((n, 1))
        P = np.zeros((n, n))
        for s in self.order:
            a = NB * self.index[s]
            P[a:a + NB, a:a + NB] = np.diag([UNPLACED_SIGMA_M**2] * 2 + [0.5**2] * 2
                                            + [UNKNOWN_SIGMA_RAD**2,
                                               self.p.drift_sigma_rad_s**2])
        self.ekf.P = P
        self._pin_reference()
        self.t_s: float | None = None          # time of the filter state
        self.placed = {s: s == self.ref for s in self.order}
        self.yaws = {s: _Yaw() for s in self.order}
        self.last_seen: dict[tuple[int, int], _Sighting] = {}
        self._next_along_s = {s: -math.inf for s in self.order}
        self.gated_in_row: dict[tuple[int, int], int] = {}
        # (time, seq, sighting, x, P, placed) after each applied sighting: the replay buffer
        self._history: list[tuple[float, int, _Sighting, np.ndarray, np.ndarray, dict]] = []
        self._base: tuple[float | None, np.ndarray, np.ndarray, dict] = (
            None, self.ekf.x.copy(), self.ekf.P.copy(), dict(self.placed))
        self._seq = 0
        self.counts = {"applied": 0, "gated": 0, "late": 0, "mutual": 0, "replayed": 0,
                       "no_yaw": 0, "reinit": 0}

    # -- inputs ------------------------------------------------------------------------------

    def on_telemetry(self, sysid: int, t_s: float, yaw_rad: float, yaw_rate_rad_s: float,
                     height_m: float) -> None:
        if sysid in self.yaws:
            self.yaws[sysid].add(t_s, yaw_rad, yaw_rate_rad_s, height_m)
            if t_s >= self._next_along_s[sysid]:
                self._next_along_s[sysid] = t_s + 1.0 / self.p.sideslip_rate_hz
                self._add(_Along(t_s, sysid))

    def on_reboot(self, sysid: int) -> None:
        """A blimp restarted: its gyro yaw starts again from 0, so its offset is unknown again
        (and, if it was the reference, the reference passes to the best-known other blimp)."""
        if sysid not in self.index:
            return
        self.yaws[sysid] = _Yaw()
        if sysid == self.ref and len(self.order) > 1:
            others = [s for s in self.order if s != sysid]
            self.set_leader(min(others, key=lambda s: self._var(s, 4)))
        a = NB * self.index[sysid] + 4          # its position stays: only the offset goes
        P = self.ekf.P
        P[a:a + 2, :] = 0.0
        P[:, a:a + 2] = 0.0
        P[a, a] = UNKNOWN_SIGMA_RAD**2
        P[a + 1, a + 1] = self.p.drift_sigma_rad_s**2
        self.ekf.x[a:a + 2] = 0.0
        self._reset_history()

    def on_detections(self, observer: int, t_s: float, detections: list[Detection]) -> None:
        """Every detection of one camera frame captured at t_s (eqs 2-3 -> range, bearing)."""
        cal = self.cal.get(observer)
        if cal is None or observer not in self.index:
            return
        for det in detections:
            if det.sysid not in self.index or det.sysid == observer or not det.length_px > 0:
                continue
            s = self.p.pixel_sigma_px
            sb = max(2.0 * s / cal.focal_px, self.p.bearing_sigma_floor_rad)
            if det.clipped:
                sighting = clipped_sighting(t_s, observer, det, cal, sb)
            else:
                rel = relative_position(det, cal)
                sd = math.hypot(rel.distance_m * s / det.length_px,
                                self.p.range_sigma_frac * rel.distance_m)
                sighting = _Sighting(t_s, observer, det.sysid, rel.distance_m, rel.bearing_rad,
                                     sd, sb)
            self._add(sighting)

    def set_leader(self, leader: int) -> None:
        """Re-express the state in another blimp's frame (a leader switch)."""
        if leader == self.ref or leader not in self.index:
            return
        x, P = self.ekf.x, self.ekf.P
        J = self._rebase_jacobian(x, leader)
        self.ekf.x = self._rebase(x, leader)
        self.ekf.P = J @ P @ J.T
        self.ref = leader
        self._pin_reference()
        self.placed[leader] = True
        self._reset_history()

    # -- the filter ----------------------------------------------------------------------------

    def _var(self, sysid: int, k: int) -> float:
        a = NB * self.index[sysid] + k
        return float(self.ekf.P[a, a])

    def _position_sigma(self, sysid: int, P: np.ndarray | None = None) -> float:
        P = self.ekf.P if P is None else P
        a = NB * self.index[sysid]
        return float(math.sqrt(max(np.linalg.eigvalsh(P[a:a + 2, a:a + 2]).max(), 0.0)))

    def _heading_known(self, sysid: int) -> bool:
        return math.sqrt(max(self._var(sysid, 4), 0.0)) < self.p.heading_known_rad

    def _position_known(self, sysid: int) -> bool:
        return self.placed[sysid] and self._position_sigma(sysid) < self.p.position_known_m

    def _predict(self, t_s: float) -> None:
        if self.t_s is None:
            self.t_s = t_s
            return
        dt = t_s - self.t_s
        if dt <= 0.0:
            return
        self.ekf.F, self.ekf.Q = self._transition_for(dt)
        self.ekf.predict()
        self.t_s = t_s

    def _transition_for(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """_transition(dt), kept: the same intervals recur (frame and control periods)."""
        key = (dt, self.ref)
        fq = self._transitions.get(key)
        if fq is None:
            if len(self._transitions) >= 512:
                self._transitions.clear()
            fq = self._transitions[key] = self._transition(dt)
        return fq

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Every blimp at constant velocity with white acceleration (filterpy's discrete white
        noise), positions relative to the reference's: p_k += (v_k - v_ref) dt; each offset
        drifts at a rate that walks. The reference's position and offset stay zero."""
        n = NB * len(self.order)
        plan = self._plans.get(self.ref)
        if plan is None:
            plan = self._plans[self.ref] = self._transition_plan()
        (f_plus, f_minus), (q_rows, q_cols, qb_rows, qb_cols), A = plan
        F, Q_abs = np.eye(n), np.zeros((n, n))
        q = Q_discrete_white_noise(2, dt, self.p.accel_sigma_m_s2**2)
        qb = Q_discrete_white_noise(2, dt, self.p.drift_walk_rad2_s3)
        qb[0, 0] += self.p.offset_walk_rad2_s * dt
        F[f_plus] = dt
        F[f_minus] = -dt
        Q_abs[q_rows, q_cols] = np.tile(q.ravel(), len(q_rows) // 4)
        Q_abs[qb_rows, qb_cols] = np.tile(qb.ravel(), len(qb_rows) // 4)
        return F, A @ Q_abs @ A.T

    def _transition_plan(self):
        """Where _transition puts dt, -dt, q and qb for the current reference (fixed while the
        reference is), and the projection A: built once per reference, not per interval."""
        n = NB * len(self.order)
        A = np.eye(n)
        plus, minus, q_rc, qb_rc = [], [], [], []
        r = NB * self.index[self.ref]
        for s in self.order:
            a = NB * self.index[s]
            for axis in (0, 1):
                ix = (a + axis, a + 2 + axis)
                q_rc += [(i, j) for i in ix for j in ix]
                if s != self.ref:
                    plus.append((a + axis, a + 2 + axis))
                    minus.append((a + axis, r + 2 + axis))
                    A[a + axis, r + axis] = -1.0
            if s != self.ref:
                plus.append((a + 4, a + 5))
                qb_rc += [(i, j) for i in (a + 4, a + 5) for j in (a + 4, a + 5)]
        for k in (0, 1, 4, 5):
            A[r + k, :] = 0.0            # the reference's own position and offset: zero

        def cells(pairs):
            return (np.array([p[0] for p in pairs], int), np.array([p[1] for p in pairs], int))
        q_rows, q_cols = cells(q_rc)
        qb_rows, qb_cols = cells(qb_rc)
        return (cells(plus), cells(minus)), (q_rows, q_cols, qb_rows, qb_cols), A

    def _yaw(self, sysid: int, t_s: float) -> float | None:
        return self.yaws[sysid].yaw_at(t_s, self.p.telemetry_extrapolate_s)

    def _add(self, sighting: _Sighting | _Along) -> None:
        """Apply one sighting at its capture time: at once when it is the newest, else by
        replaying the buffer from just before it (a camera that delivers late)."""
        self._seq += 1
        t = sighting.t_s
        if self.t_s is None or t >= self.t_s:
            self._apply(sighting)
            self._remember(sighting)
            return
        base_t = self._base[0]
        if base_t is not None and t < base_t or t < self.t_s - self.p.replay_s:
            self.counts["late"] += 1
            return
        self.counts["replayed"] += 1
        k = bisect.bisect_right([h[0] for h in self._history], t)
        later = [h[2] for h in self._history[k:]]
        if k > 0:
            tt, _, _, x, P, placed = self._history[k - 1]
        else:
            tt, x, P, placed = self._base
        self.ekf.x, self.ekf.P, self.t_s, self.placed = x.copy(), P.copy(), tt, dict(placed)
        del self._history[k:]
        for s in [sighting, *later]:
            self._apply(s)
            self._remember(s)

    def _remember(self, sighting: _Sighting | _Along) -> None:
        self._history.append((sighting.t_s, self._seq, sighting, self.ekf.x.copy(),
                              self.ekf.P.copy(), dict(self.placed)))
        if isinstance(sighting, _Sighting):
            self.last_seen[(sighting.observer, sighting.target)] = sighting
        while self._history and self._history[0][0] < self.t_s - self.p.replay_s:
            t0, _, _, x, P, placed = self._history.pop(0)
            self._base = (t0, x, P, placed)

    def _reset_history(self) -> None:
        self._history.clear()
        self._base = (self.t_s, self.ekf.x.copy(), self.ekf.P.copy(), dict(self.placed))

    def _apply(self, m: _Sighting | _Along) -> None:
        self._predict(m.t_s)
        if isinstance(m, _Along):
            self._update_along(m)
            return
        o, t = m.observer, m.target
        yaw_o = self._yaw(o, m.t_s)
        if yaw_o is None:
            self.counts["no_yaw"] += 1
            return
        self._mutual(m, yaw_o)
        if m.distance_m is None:                       # bearing only: keeps a known layout
            if self._heading_known(o) and self.placed[o] and self.placed[t]:
                self._update_bearing(m, yaw_o)
            return
        if self._heading_known(o) and not self.placed[o] and self._position_known(t):
            self._place_observer(m, yaw_o)   # its heading known (a cue), the target placed
            return
        if self._heading_known(o) and self.placed[o]:
            if not self.placed[t] and t != self.ref:
                self._place_target(m, yaw_o)
            else:
                self._update_range_bearing(m, yaw_o)
            return
        # the observer's heading is unknown: its own sighting gives it once both positions
        # are known (others' sightings placed it). Until then it tells nothing that a Gaussian
        # holds: the observer is somewhere on a circle round the target (a range-only update
        # there collapses the circle onto the tangent at the first guess: not done).
        if self._position_known(o) and self._position_known(t):
            self._init_heading(m, yaw_o)
            self._update_range_bearing(m, yaw_o)

    # measurement models: one small function each (Crazyflie's mm_*.c)

    def _blocks(self, s: int) -> tuple[int, int, int]:
        a = NB * self.index[s]
        return a, a + 1, a + 4

    def _h_range_bearing(self, x: np.ndarray, o: int, t: int, yaw_o: float) -> np.ndarray:
        on, oe, ob = self._blocks(o)
        tn, te, _ = self._blocks(t)
        h = yaw_o + x[ob, 0]
        d = np.array([x[tn, 0] - x[on, 0], x[te, 0] - x[oe, 0]]) - self.ahead[o] * _dir(h)
        return np.array([[math.hypot(d[0], d[1])], [wrap(math.atan2(d[1], d[0]) - h)]])

    def _H_range_bearing(self, x: np.ndarray, o: int, t: int, yaw_o: float) -> np.ndarray:
        on, oe, ob = self._blocks(o)
        tn, te, _ = self._blocks(t)
        h = yaw_o + x[ob, 0]
        a = self.ahead[o]
        d = np.array([x[tn, 0] - x[on, 0], x[te, 0] - x[oe, 0]]) - a * _dir(h)
        r2 = max(float(d @ d), 1e-6)
        r = math.sqrt(r2)
        H = np.zeros((2, len(x)))
        dr = d / r                                   # d range / d(p_t)
        db = np.array([-d[1], d[0]]) / r2            # d atan2 / d(p_t)
        dd_dh = a * np.array([math.sin(h), -math.cos(h)])   # d(d) / d h
        H[0, tn], H[0, te] = dr
        H[0, on], H[0, oe] = -dr
        H[0, ob] = float(dr @ dd_dh)
        H[1, tn], H[1, te] = db
        H[1, on], H[1, oe] = -db
        H[1, ob] = float(db @ dd_dh) - 1.0
        return H

    def _gated(self, z: np.ndarray, R: np.ndarray, H: np.ndarray, hx: np.ndarray,
               gate: float, key: tuple[int, int], angle_rows: tuple[int, ...]) -> bool:
        y = z - hx
        for r in angle_rows:
            y[r, 0] = wrap(y[r, 0])
        S = H @ self.ekf.P @ H.T + R
        try:
            m2 = (y.T @ np.linalg.solve(S, y)).item()
        except np.linalg.LinAlgError:
            m2 = math.inf
        if not math.isfinite(m2) or m2 > gate:
            self.counts["gated"] += 1
            self.gated_in_row[key] = self.gated_in_row.get(key, 0) + 1
            return False
        self.gated_in_row[key] = 0
        return True

    def _ekf_update(self, z: np.ndarray, R: np.ndarray, H: np.ndarray, hx: np.ndarray,
                    angle_rows: tuple[int, ...]) -> None:
        def residual(a, b):
            y = a - b
            for r in angle_rows:
                y[r, 0] = wrap(y[r, 0])
            return y
        self.ekf.update(z, lambda _x: H, lambda _x: hx, R=R, residual=residual)
        self._pin_reference()
        self.counts["applied"] += 1

    def _pin_reference(self) -> None:
        """The reference is the frame's origin and its gyro the frame's axes: its position and
        offset are zero, exactly (its velocity is a state like any other)."""
        a = NB * self.index[self.ref]
        for k in (0, 1, 4, 5):
            self.ekf.x[a + k] = 0.0
            self.ekf.P[a + k, :] = 0.0
            self.ekf.P[:, a + k] = 0.0

    def _update_range_bearing(self, m: _Sighting, yaw_o: float) -> None:
        x = self.ekf.x
        H = self._H_range_bearing(x, m.observer, m.target, yaw_o)
        hx = self._h_range_bearing(x, m.observer, m.target, yaw_o)
        z = np.array([[m.distance_m], [m.bearing_rad]])
        R = np.diag([m.distance_sigma_m**2, m.bearing_sigma_rad**2])
        key = (m.observer, m.target)
        if self._gated(z, R, H, hx, self.p.gate_chi2_2dof, key, (1,)):
            self._ekf_update(z, R, H, hx, (1,))
        elif self.gated_in_row[key] >= self.p.reinit_after:
            # sightings that keep disagreeing: whichever of the two is the less sure of is
            # wrong; the target restarts where the sighting puts it, an observer is lost
            self.counts["reinit"] += 1
            self.gated_in_row[key] = 0
            if m.target != self.ref and (m.observer == self.ref or self._position_sigma(
                    m.target) >= self._position_sigma(m.observer)):
                self._place_target(m, yaw_o)
            elif self.p.reinit_keeps_heading and self._position_known(m.target):
                self._place_observer(m, yaw_o)
            else:
                self._lose(m.observer)

    def _update_bearing(self, m: _Sighting, yaw_o: float) -> None:
        x = self.ekf.x
        H = self._H_range_bearing(x, m.observer, m.target, yaw_o)[1:]
        full = self._h_range_bearing(x, m.observer, m.target, yaw_o)
        hx = full[1:].copy()
        var = m.bearing_sigma_rad**2
        if m.edge:
            # the edge lies atan(w / d) off the centre: w the outline's half width at the view
            # angle phi the layout gives (sqrt((L sin phi)^2 + (D cos phi)^2) / 2), else
            # halfway between side-on and end-on with that spread; d the predicted range
            rng = max(float(full[0, 0]), self.ahead[m.target])
            big, small = m.half_widths_m
            yaw_t = self._yaw(m.target, m.t_s)
            if yaw_t is not None and self._heading_known(m.target):
                _, _, ob = self._blocks(m.observer)
                _, _, tb = self._blocks(m.target)
                phi = yaw_o + x[ob, 0] + float(full[1, 0]) - (yaw_t + x[tb, 0])
                half = math.hypot(big * math.sin(phi), small * math.cos(phi))
                spread = EDGE_WIDTH_SIGMA_M
            else:
                half, spread = (big + small) / 2.0, (big - small) / 2.0
            hx[0, 0] = wrap(hx[0, 0] + m.edge * math.atan(half / rng))
            var += (spread / rng) ** 2
        z = np.array([[m.bearing_rad]])
        R = np.array([[var]])
        if self._gated(z, R, H, hx, self.p.gate_chi2_1dof, (m.observer, m.target), (0,)):
            self._ekf_update(z, R, H, hx, (0,))

    def _update_along(self, m: _Along) -> None:
        """A blimp flies along its nose (fins, no side thrust): its velocity across its heading
        h = yaw + b is zero, to sideslip_sigma. Where the others' sightings give its velocity,
        this ties b to the direction it moves: the motion cue to its heading."""
        k = m.sysid
        if k != self.ref and not (self.placed[k] and self._heading_known(k)):
            return
        yaw = self._yaw(k, m.t_s)
        if yaw is None:
            return
        a = NB * self.index[k]
        x = self.ekf.x
        h = yaw + x[a + 4, 0]
        vn, ve = x[a + 2, 0], x[a + 3, 0]
        H = np.zeros((1, len(x)))
        H[0, a + 2], H[0, a + 3] = -math.sin(h), math.cos(h)
        H[0, a + 4] = -(math.cos(h) * vn + math.sin(h) * ve)
        hx = np.array([[-math.sin(h) * vn + math.cos(h) * ve]])
        z = np.zeros((1, 1))
        R = np.array([[self.p.sideslip_sigma_m_s**2]])
        if self._gated(z, R, H, hx, self.p.gate_chi2_1dof, (k, k), ()):
            self._ekf_update(z, R, H, hx, ())

    # small geometric solvers: where the filter has no linearisation point yet

    def _set_block(self, s: int, pos: np.ndarray, pos_cov: np.ndarray) -> None:
        """Blimp s placed at pos (a first sighting): its position and velocity restart with no
        correlation to the rest."""
        a = NB * self.index[s]
        P = self.ekf.P
        for k in range(4):
            P[a + k, :] = 0.0
            P[:, a + k] = 0.0
        self.ekf.x[a:a + 2, 0] = pos
        self.ekf.x[a + 2:a + 4, 0] = 0.0
        P[a:a + 2, a:a + 2] = pos_cov
        P[a + 2, a + 2] = P[a + 3, a + 3] = 0.3**2
        self.placed[s] = True

    def _lose(self, s: int) -> None:
        """Nothing is known of blimp s any more (its own sightings contradict its estimate and
        nobody else's fix it): unplaced, its offset unknown, until sightings place it again."""
        a = NB * self.index[s]
        P = self.ekf.P
        P[a:a + NB, :] = 0.0
        P[:, a:a + NB] = 0.0
        P[a:a + NB, a:a + NB] = np.diag([UNPLACED_SIGMA_M**2] * 2 + [0.5**2] * 2
                                        + [UNKNOWN_SIGMA_RAD**2, self.p.drift_sigma_rad_s**2])
        self.ekf.x[a:a + NB] = 0.0
        self.placed[s] = False

    def _place_target(self, m: _Sighting, yaw_o: float) -> None:
        """An observer of known pose sees t: t = p_o + a dir(h_o) + d dir(h_o + psi)."""
        on, oe, _ = self._blocks(m.observer)
        x, P = self.ekf.x, self.ekf.P
        arm, ray, range_cov, bearing_cov = self._sighting_spread(m, yaw_o)
        pos = np.array([x[on, 0], x[oe, 0]]) + arm + ray
        self._set_block(m.target, pos, P[on:on + 2, on:on + 2] + range_cov + bearing_cov)

    def _place_observer(self, m: _Sighting, yaw_o: float) -> None:
        """An observer of known heading sees a placed t: p_o = p_t - a dir(h_o) - d dir(h_o +
        psi)."""
        tn, te, _ = self._blocks(m.target)
        x, P = self.ekf.x, self.ekf.P
        arm, ray, range_cov, bearing_cov = self._sighting_spread(m, yaw_o)
        pos = np.array([x[tn, 0], x[te, 0]]) - arm - ray
        self._set_block(m.observer, pos, P[tn:tn + 2, tn:tn + 2] + range_cov + bearing_cov)

    def _sighting_spread(self, m: _Sighting, yaw_o: float) -> tuple[np.ndarray, ...]:
        """A sighting by an observer of known heading h_o: the target's centre relative to the
        observer's is a_o dir(h_o) + d dir(h_o + psi) (the camera's lever, the ray); that
        vector's covariance from the range, and from the bearing and the heading (the
        positions' own not included)."""
        _, _, ob = self._blocks(m.observer)
        h = yaw_o + self.ekf.x[ob, 0]
        u = _dir(h + m.bearing_rad)
        perp = np.array([-u[1], u[0]])
        arm = m.distance_m + self.ahead[m.observer]
        return (self.ahead[m.observer] * _dir(h), m.distance_m * u,
                m.distance_sigma_m**2 * np.outer(u, u),
                arm**2 * (m.bearing_sigma_rad**2 + self.ekf.P[ob, ob]) * np.outer(perp, perp))

    def _init_heading(self, m: _Sighting, yaw_o: float) -> None:
        """o and t at known positions, o sees t at psi: p_t - p_o = Rot(h_o) W, with W =
        (a + d cos psi, d sin psi) in o's body frame, so h_o = angle(p_t - p_o) - angle(W)."""
        on, oe, ob = self._blocks(m.observer)
        tn, te, _ = self._blocks(m.target)
        x, P = self.ekf.x, self.ekf.P
        d = np.array([x[tn, 0] - x[on, 0], x[te, 0] - x[oe, 0]])
        W = self.ahead[m.observer] * _dir(0.0) + m.distance_m * _dir(m.bearing_rad)
        h = math.atan2(d[1], d[0]) - math.atan2(W[1], W[0])
        r = max(float(np.linalg.norm(d)), 0.3)
        s2 = (self._position_sigma(m.observer)**2 + self._position_sigma(m.target)**2) / r**2 \
            + m.bearing_sigma_rad**2
        P[ob, :] = 0.0
        P[:, ob] = 0.0
        P[ob, ob] = s2
        x[ob, 0] = wrap(h - yaw_o)

    def _mutual(self, m: _Sighting, yaw_o: float) -> None:
        """o sees t and t saw o within mutual_window_s: the two sightings give t's heading in
        o's frame exactly. In o's frame T = a_o dir(0) + d_ot dir(psi_ot) is t's centre, and
        -T = Rot(h) (a_t dir(0) + d_to dir(psi_to)) = Rot(h) W; so h = angle(-T) - angle(W).
        A linear measurement of b_t - b_o = h - (yaw_t - yaw_o)."""
        back = self.last_seen.get((m.target, m.observer))
        if (back is None or m.distance_m is None or back.distance_m is None
                or abs(back.t_s - m.t_s) > self.p.mutual_window_s):
            return
        yaw_t = self._yaw(m.target, back.t_s)
        if yaw_t is None:
            return
        T = self.ahead[m.observer] * _dir(0.0) + m.distance_m * _dir(m.bearing_rad)
        W = self.ahead[m.target] * _dir(0.0) + back.distance_m * _dir(back.bearing_rad)
        h = math.atan2(-T[1], -T[0]) - math.atan2(W[1], W[0])
        if self._relative_heading(m.target, m.observer, wrap(h - (yaw_t - yaw_o)),
                                  self.p.mutual_sigma_rad**2, (-m.observer, -m.target)):
            self.counts["mutual"] += 1

    def _relative_heading(self, t: int, o: int, z_rad: float, var: float,
                          key: tuple[int, int]) -> bool:
        """A measurement z_rad of b_t - b_o (variance var): where one of the two offsets is
        unknown it is set from the other (not a linearised update from "anything"), else a
        gated EKF update. True when applied."""
        _, _, ob = self._blocks(o)
        _, _, tb = self._blocks(t)
        x, P = self.ekf.x, self.ekf.P
        H = np.zeros((1, len(x)))
        H[0, tb], H[0, ob] = 1.0, -1.0
        z = np.array([[z_rad]])
        hx = H @ x
        R = np.array([[var]])
        for unknown, known, sign in ((tb, ob, 1.0), (ob, tb, -1.0)):
            if P[unknown, unknown] >= UNKNOWN_SIGMA_RAD**2 / 4 \
                    and P[known, known] < UNKNOWN_SIGMA_RAD**2 / 4:
                P[unknown, :] = 0.0
                P[:, unknown] = 0.0
                P[unknown, unknown] = var + P[known, known]
                x[unknown, 0] = wrap(x[known, 0] + sign * z_rad)
                return True
        if self._gated(z, R, H, hx, self.p.gate_chi2_1dof, key, (0,)):
            self._ekf_update(z, R, H, hx, (0,))
            return True
        return False

    # -- re-expressing the state in another blimp's frame ------------------------------------

    def _rebase(self, x: np.ndarray, new: int) -> np.ndarray:
        """The state in blimp new's frame: positions relative to it, every vector turned by
        -b_new, every offset and drift less new's."""
        a = NB * self.index[new]
        pr, br, dr = x[a:a + 2, 0].copy(), x[a + 4, 0], x[a + 5, 0]
        R = _rot(-br)
        out = x.copy()
        for s in self.order:
            k = NB * self.index[s]
            out[k:k + 2, 0] = R @ (x[k:k + 2, 0] - pr)
            out[k + 2:k + 4, 0] = R @ x[k + 2:k + 4, 0]
            out[k + 4, 0] = wrap(x[k + 4, 0] - br)
            out[k + 5, 0] = x[k + 5, 0] - dr
        return out

    def _rebase_jacobian(self, x: np.ndarray, new: int) -> np.ndarray:
        n = len(x)
        J = np.zeros((n, n))
        base = self._rebase(x, new)
        for j in range(n):
            dx = np.zeros((n, 1))
            dx[j, 0] = 1e-6
            col = (self._rebase(x + dx, new) - base)[:, 0]
            for s in self.order:
                k = NB * self.index[s] + 4
                col[k] = wrap(col[k])
            J[:, j] = col / 1e-6
        return J

    # -- output ------------------------------------------------------------------------------

    def estimate(self, t_s: float, leader: int | None = None) -> LayoutEstimate:
        """The layout predicted to t_s, in the leader's frame. The filter is not advanced (a
        prediction of a copy); a `leader` other than the reference re-expresses it first
        (set_leader). Without the leader's yaw, its frame has no axes: nobody else is observable."""
        if leader is not None and leader != self.ref and leader in self.index:
            self.set_leader(leader)
        x, P = self.ekf.x.copy(), self.ekf.P.copy()
        if self.t_s is not None and t_s > self.t_s:
            F, Q = self._transition_for(t_s - self.t_s)
            x, P = F @ x, F @ P @ F.T + Q
        yaw_ref = self._yaw(self.ref, t_s)
        oriented = yaw_ref is not None      # without the leader's yaw, its frame's axes are not
        yaw_ref = yaw_ref if oriented else 0.0
        R2 = _rot(-yaw_ref)
        blimps = {}
        for s in self.order:
            a = NB * self.index[s]
            J = np.zeros((3, len(x)))
            J[0:2, a:a + 2] = R2
            J[2, a + 4] = 1.0
            pos = R2 @ x[a:a + 2, 0]
            yaw_s = self._yaw(s, t_s)
            heading = wrap((yaw_s if yaw_s is not None else 0.0) + x[a + 4, 0] - yaw_ref)
            cov = J @ P @ J.T
            if s != self.ref and (yaw_s is None or not oriented):
                cov[2, 2] = max(cov[2, 2], UNKNOWN_SIGMA_RAD**2)
            if s != self.ref and not oriented:
                cov[:2, :2] += np.eye(2) * float(x[a, 0]**2 + x[a + 1, 0]**2)
            ps = float(math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)))
            hs = float(math.sqrt(max(cov[2, 2], 0.0)))
            height, hsig = self._height(s, t_s)
            blimps[s] = BlimpEstimate(
                s, float(pos[0]), float(pos[1]), heading, height, cov, hsig, self.placed[s],
                self.placed[s] and ps < self.p.observable_position_m
                and hs < self.p.observable_heading_rad, ps, hs)
        return LayoutEstimate(t_s, self.ref, blimps)

    def forward_speed(self, sysid: int, t_s: float) -> tuple[float, float] | None:
        """sysid's speed along its own nose [m/s] and that figure's sigma: its velocity in the
        filter (which a prediction leaves as it is) on its heading at t_s (gyro yaw plus
        offset). None where the layout has not placed it, has no yaw of it or has not observed
        its offset: a velocity the filter never measured is its prior, not a speed."""
        if sysid not in self.index or not self.placed[sysid]:
            return None
        if sysid != self.ref and not self._heading_known(sysid):
            return None
        yaw = self._yaw(sysid, t_s)
        if yaw is None:
            return None
        a = NB * self.index[sysid]
        x, P = self.ekf.x, self.ekf.P
        h = yaw + float(x[a + 4, 0])
        nose, across = _dir(h), _dir(h + 0.5 * math.pi)
        v = x[a + 2:a + 4, 0]
        var = float(nose @ P[a + 2:a + 4, a + 2:a + 4] @ nose)
        var += float(across @ v) ** 2 * float(P[a + 4, a + 4])   # the heading's share
        return float(nose @ v), math.sqrt(max(var, 0.0))

    def _height(self, s: int, t_s: float) -> tuple[float | None, float]:
        samples = self.yaws[s].samples
        if not samples or t_s - samples[-1][0] > self.p.telemetry_stale_s:
            return None, math.inf
        return float(samples[-1][3]), self.p.height_sigma_m
