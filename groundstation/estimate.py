"""Relative position of a seen blimp from one monocular camera, paper eqs (1)-(3):
f = d0 l0_f / L0; z = f L0 / l_f (= d0 l0_f / l_f); x = L0 (i - i0) / l_f; y = L0 (j - j0) / l_f;
d = sqrt(x^2 + z^2), psi = arcsin(x / d). Camera frame: x right, y down, z forward; psi > 0 when
the target is to the right. A filterpy Kalman filter per (observer, target) pair smooths d, psi
and y, estimates the range rate, bridges short dropouts and gates outliers. Time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from groundstation.config import Calibration
from groundstation.vision import Detection


def focal_length_px(d0_m: float, l0_f_px: float, l0_m: float) -> float:
    """Eq (1): the focal length from the apparent length l0_f of a body of length L0 at d0."""
    return d0_m * l0_f_px / l0_m


@dataclass(frozen=True)
class RelativePosition:
    x_m: float          # right of the camera axis
    y_m: float          # below the camera axis
    z_m: float          # along the camera axis (depth)
    distance_m: float   # horizontal distance, eq (3)
    bearing_rad: float  # psi of eq (3), positive to the right


def relative_position(det: Detection, cal: Calibration) -> RelativePosition:
    """Eqs (2)-(3) for one detection; L0 is the real length behind the detection's l_f.
    A whole-envelope silhouette (tinted livery) is corrected for perspective, see below."""
    i0, j0 = cal.principal_point_px
    i, j = det.centre_px
    l0, lf = det.reference_m, det.length_px
    z = cal.focal_px * l0 / lf
    x = l0 * (i - i0) / lf
    y = l0 * (j - j0) / lf
    if det.method == "silhouette" and det.body_length_m > l0:
        x, y, z = _silhouette_correction(det, cal, x, y, z)
    d = math.hypot(x, z)
    return RelativePosition(x, y, z, d, math.asin(x / d))


def _silhouette_correction(det: Detection, cal: Calibration, x: float, y: float,
                           z: float) -> tuple[float, float, float]:
    """Beyond the paper: an ellipsoid's outline is the tangent cone's, so its apparent diameter
    at centre range t is f D / sqrt(t^2 - a^2), where a is the semi-axis along the line of
    sight (L/2 seen end-on, D/2 seen from the side). Eq (2) thus gives sqrt(t^2 - a^2); the
    outline's aspect w/h = sqrt(L^2 sin^2 phi + D^2 cos^2 phi) / D gives the view angle phi
    and so a. At 1.5 m end-on this is a 3.6 % correction, at 1 m 8 %."""
    big, small = det.body_length_m / 2.0, det.reference_m / 2.0
    aspect = det.bbox_px[2] / det.length_px if det.length_px > 0 else 1.0
    ratio2 = (det.body_length_m / det.reference_m) ** 2
    sin2 = min(max((aspect * aspect - 1.0) / (ratio2 - 1.0), 0.0), 1.0)
    a2 = big * big * (1.0 - sin2) + small * small * sin2
    rng = math.sqrt(x * x + y * y + z * z)
    scale = math.sqrt(rng * rng + a2) / rng
    return x * scale, y * scale, z * scale


def bearing_only(det: Detection, cal: Calibration) -> float:
    """psi without l_f: arcsin(x / d) = atan((i - i0) / f), usable for a clipped detection."""
    return math.atan((det.centre_px[0] - cal.principal_point_px[0]) / cal.focal_px)


# The measurement models: [d, psi, y] from eqs (2)-(3), or psi alone (a clipped detection).
H_FULL = np.zeros((3, 6))
H_FULL[0, 0] = H_FULL[1, 2] = H_FULL[2, 4] = 1.0
H_BEARING = np.zeros((1, 6))
H_BEARING[0, 2] = 1.0
H_RANGE = np.zeros((1, 6))
H_RANGE[0, 0] = 1.0
# a clipped outline's l_f, less these, for the detector's noise (clipped_range_max)
CLIP_LENGTH_FRACTION = 0.93
CLIP_LENGTH_MARGIN_PX = 1.0


def clipped_range_max(det: Detection, cal: Calibration, bearing_rad: float) -> float | None:
    """The farthest a clipped detection's target can be at bearing_rad [m, horizontal]: its
    outline in view is no taller than the whole one, so eq (2) on the visible l_f (less a noise
    margin) bounds the depth z from above, and d <= z / (cos(psi) cos^2(theta)), theta the
    outline's angle above or below the axis (perspective draws an outline off the axis
    taller); plus the silhouette's tangent-cone term at its largest (half the envelope's
    length), or a band's radius (the band is on the hull's near side). None where too little
    is in view to bound anything (docs/groundstation.md "Estimation")."""
    lf = det.length_px * CLIP_LENGTH_FRACTION - CLIP_LENGTH_MARGIN_PX
    c = math.cos(bearing_rad)
    if not (lf > 0.0 and c > 0.1):
        return None
    # above or below the axis the outline is drawn taller (perspective): at most 1 / cos^2
    cos2_v = 1.0 / (1.0 + ((det.centre_px[1] - cal.principal_point_px[1]) / cal.focal_px) ** 2)
    d = cal.focal_px * det.reference_m / lf / c / cos2_v
    if det.method == "silhouette" and det.body_length_m > det.reference_m:
        d = math.hypot(d, det.body_length_m / 2.0)
    else:       # a band (or a marker) is on the hull's near side: up to its radius nearer
        d += det.reference_m / 2.0
    return d


@dataclass(frozen=True)
class TrackParams:
    bridge_s: float = 1.0             # predict through dropouts up to this age, then invalid
    seen_s: float = 0.4               # "sees" (for the leader switch): an update this recent
    gate_chi2: float = 16.27          # 3 dof, p = 0.999 (11.34 for bearing only would be 1 dof)
    gate_chi2_1dof: float = 10.83     # 1 dof, p = 0.999
    reinit_after: int = 5             # consecutive gated measurements -> restart on them
    pixel_sigma_px: float = 0.7       # detector noise on i, j and l_f
    range_accel_sigma_m_s2: float = 0.4
    bearing_accel_sigma_rad_s2: float = 1.0
    vertical_accel_sigma_m_s2: float = 0.3
    # a clipped detection bounds the range from above (clipped_range_max): a track farther
    # than that bound is brought to it
    clipped_range_bound: bool = True
    clipped_range_sigma: float = 0.05     # ... with this relative sigma


@dataclass(frozen=True)
class TrackEstimate:
    target_sysid: int
    distance_m: float
    range_rate_m_s: float
    bearing_rad: float
    bearing_rate_rad_s: float
    vertical_offset_m: float          # target below the camera axis (y of eq 2)
    age_s: float                      # since the last accepted measurement
    valid: bool                       # age <= bridge_s
    seen: bool                        # age <= seen_s
    distance_sigma_m: float


class Track:
    """Kalman filter on [d, d', psi, psi', y, y'] (constant velocity) for one (observer, target)
    pair. Measurements [d, psi, y] from eqs (2)-(3), or psi alone from a clipped detection (and
    the upper bound of the range its outline gives, where the track is beyond it). The
    observer's own yaw rate (gyro, positive nose right) enters as a control input: psi' -= r."""

    def __init__(self, target_sysid: int, cal: Calibration, params: TrackParams | None = None):
        self.target_sysid = target_sysid
        self.cal = cal
        self.p = params or TrackParams()
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.t_s: float | None = None        # time of the state
        self.last_update_s: float | None = None
        self.rejected_in_row = 0
        self.accepted = 0
        self.rejected = 0
        self._transitions: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    # -- models -------------------------------------------------------------------------------

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F, Q and the yaw-rate input's B for an interval dt, kept per dt: the camera's
        frame interval recurs, and building them costs more than the filter step."""
        fqb = self._transitions.get(dt)
        if fqb is not None:
            return fqb
        F = np.eye(6)
        Q = np.zeros((6, 6))
        sigmas = (self.p.range_accel_sigma_m_s2, self.p.bearing_accel_sigma_rad_s2,
                  self.p.vertical_accel_sigma_m_s2)
        for k, q in enumerate(sigmas):
            a = 2 * k
            F[a, a + 1] = dt
            # white-acceleration noise for one constant-velocity pair
            Q[a:a + 2, a:a + 2] = q * q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        B = np.zeros((6, 1))
        B[2, 0] = -dt
        if len(self._transitions) >= 64:
            self._transitions.clear()
        self._transitions[dt] = F, Q, B
        return F, Q, B

    def _noise(self, rel: RelativePosition, det: Detection) -> np.ndarray:
        s = self.p.pixel_sigma_px
        f = self.cal.focal_px
        sd = max(rel.distance_m * s / det.length_px, 0.005)   # d = f L0 / l_f
        return np.diag([sd * sd, (s / f) ** 2, (rel.z_m * s / f) ** 2 + (0.05 * sd) ** 2])

    # -- steps --------------------------------------------------------------------------------

    def predict(self, t_s: float, yaw_rate_rad_s: float = 0.0) -> None:
        if self.x is None or self.t_s is None:
            return
        dt = t_s - self.t_s
        if dt <= 0.0:
            return
        F, Q, B = self._transition(dt)
        self.x, self.P = kf_predict(self.x, self.P, F, Q, np.array([[yaw_rate_rad_s]]), B)
        self.t_s = t_s

    def _start(self, t_s: float, rel: RelativePosition, det: Detection) -> None:
        R = self._noise(rel, det)
        self.x = np.array([[rel.distance_m], [0.0], [rel.bearing_rad], [0.0], [rel.y_m], [0.0]])
        self.P = np.diag([R[0, 0], 0.5**2, R[1, 1], 0.5**2, R[2, 2], 0.3**2])
        self.t_s = self.last_update_s = t_s
        self.rejected_in_row = 0

    def _gated_update(self, t_s: float, z: np.ndarray, R: np.ndarray, H: np.ndarray,
                      gate: float) -> bool:
        y = z - H @ self.x
        S = H @ self.P @ H.T + R
        m2 = (y.T @ np.linalg.solve(S, y)).item()
        if not math.isfinite(m2) or m2 > gate:
            self.rejected_in_row += 1
            self.rejected += 1
            return False
        self.x, self.P = kf_update(self.x, self.P, z, R, H)
        self.last_update_s = t_s
        self.rejected_in_row = 0
        self.accepted += 1
        return True

    def _bound_range(self, det: Detection) -> None:
        """A clipped detection's outline in view says how far the target can be at most
        (clipped_range_max at the track's bearing): a track beyond that is brought to it, a
        range measurement of the bound (sigma clipped_range_sigma of it), never gated: the
        bound is what the image shows. Nearer than the bound, nothing changes (the target may
        be nearer, the cut outline cannot say how much)."""
        bound = clipped_range_max(det, self.cal, float(self.x[2, 0]))
        if bound is None or not self.x[0, 0] > bound:
            return
        sigma = self.p.clipped_range_sigma * bound
        self.x, self.P = kf_update(self.x, self.P, np.array([[bound]]),
                                   np.array([[sigma * sigma]]), H_RANGE)

    def update(self, t_s: float, det: Detection | None, yaw_rate_rad_s: float = 0.0) -> bool:
        """Advance to t_s and fuse a detection of this target (None: not seen in this frame).
        Returns True when a measurement was accepted."""
        stale = self.x is None or self.age(t_s) > self.p.bridge_s
        if not stale:  # a stale track restarts on its next detection: nothing to predict
            self.predict(t_s, yaw_rate_rad_s)
        if det is None or not det.length_px > 0.0:
            return False
        if det.clipped:
            if stale:
                return False
            psi = bearing_only(det, self.cal)
            R = np.array([[(self.p.pixel_sigma_px / self.cal.focal_px) ** 2 * 4.0]])
            ok = self._gated_update(t_s, np.array([[psi]]), R, H_BEARING,
                                    self.p.gate_chi2_1dof)
            if ok and self.p.clipped_range_bound:
                self._bound_range(det)
            return ok
        rel = relative_position(det, self.cal)
        if stale or self.rejected_in_row >= self.p.reinit_after:
            self._start(t_s, rel, det)
            self.accepted += 1
            return True
        z = np.array([[rel.distance_m], [rel.bearing_rad], [rel.y_m]])
        return self._gated_update(t_s, z, self._noise(rel, det), H_FULL, self.p.gate_chi2)

    def age(self, t_s: float) -> float:
        return math.inf if self.last_update_s is None else t_s - self.last_update_s

    def estimate(self, t_s: float) -> TrackEstimate | None:
        if self.x is None:
            return None
        age = self.age(t_s)
        x = self.x.ravel()
        return TrackEstimate(self.target_sysid, float(x[0]), float(x[1]), float(x[2]),
                             float(x[3]), float(x[4]), age, age <= self.p.bridge_s,
                             age <= self.p.seen_s, float(math.sqrt(max(self.P[0, 0], 0.0))))


class Tracker:
    """All tracks of one observer's camera, one per target blimp."""

    def __init__(self, observer_sysid: int, cal: Calibration, target_sysids,
                 params: TrackParams | None = None):
        self.observer_sysid = observer_sysid
        self.tracks = {s: Track(s, cal, params) for s in target_sysids}

    def update(self, t_s: float, detections: list[Detection],
               yaw_rate_rad_s: float = 0.0) -> None:
        by_id = {d.sysid: d for d in detections}
        for sysid, track in self.tracks.items():
            track.update(t_s, by_id.get(sysid), yaw_rate_rad_s)

    def estimate(self, target_sysid: int, t_s: float) -> TrackEstimate | None:
        track = self.tracks.get(target_sysid)
        return None if track is None else track.estimate(t_s)

    def sees(self, target_sysid: int, t_s: float) -> bool:
        est = self.estimate(target_sysid, t_s)
        return est is not None and est.seen


@dataclass(frozen=True)
class CalibrationResult:
    focal_px: float
    l0_f_px: float          # median apparent length at d0
    frames_used: int
    l0_f_spread_px: float   # interquartile range of l_f


def calibrate(detections_per_frame: list[list[Detection]], target_sysid: int, d0_m: float,
              l0_m: float | None = None) -> CalibrationResult:
    """`blimp-gs calibrate`: eq (1) from frames of one blimp held at a known distance d0."""
    lengths = [d.length_px for dets in detections_per_frame for d in dets
               if d.sysid == target_sysid and not d.clipped]
    refs = [d.reference_m for dets in detections_per_frame for d in dets
            if d.sysid == target_sysid and not d.clipped]
    if not lengths:
        raise ValueError(f"blimp {target_sysid} was not seen whole in any of "
                         f"{len(detections_per_frame)} frames")
    l0f = float(np.median(lengths))
    q1, q3 = np.percentile(lengths, [25, 75])
    l0 = l0_m if l0_m is not None else float(np.median(refs))
    return CalibrationResult(focal_length_px(d0_m, l0f, l0), l0f, len(lengths), float(q3 - q1))
