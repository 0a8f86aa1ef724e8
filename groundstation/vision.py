"""Find the other blimps in one camera frame: centre (i, j) and apparent length l_f in pixels,
the inputs of paper eqs (2)-(3). Colour band: HSV threshold + contours, l_f is the band's
vertical extent (= f * D / depth for any yaw, visual identity contract). ArUco (DICT_4X4_50,
id = sysid): l_f is the marker's vertical side, with its own physical size as L0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundstation.config import Identity

ARUCO_DICT = cv2.aruco.DICT_4X4_50
# A detection this close to the image border may be cut off: its l_f is not a range measurement.
BORDER_MARGIN_PX = 1
MIN_BAND_AREA_PX = 12
MIN_BAND_HEIGHT_PX = 3
MIN_PIECE_AREA_PX = 3


@dataclass(frozen=True)
class Target:
    """A blimp to look for: its system id, identity and the real size behind l_f (L0)."""
    sysid: int
    identity: Identity
    l0_m: float


@dataclass(frozen=True)
class Detection:
    sysid: int
    centre_px: tuple[float, float]      # (i, j): column, row; pixel edges at integers
    length_px: float                    # l_f: apparent vertical length of the reference
    reference_m: float                  # the real length behind l_f (L0)
    area_px: float
    clipped: bool                       # touches the border: bearing usable, l_f is not
    method: str                         # "band" or "aruco"
    bbox_px: tuple[int, int, int, int]  # x, y, w, h (for drawing)


def _hue_mask(hsv: np.ndarray, identity: Identity) -> np.ndarray:
    lo, hi = identity.hue_range
    s, v = identity.sat_min, identity.val_min
    if lo <= hi:
        return cv2.inRange(hsv, (lo, s, v), (hi, 255, 255))
    return cv2.bitwise_or(cv2.inRange(hsv, (lo, s, v), (179, 255, 255)),
                          cv2.inRange(hsv, (0, s, v), (hi, 255, 255)))


class BandDetector:
    """Colour band detector: the largest blob of a blimp's hue and the pieces near it."""

    def __init__(self, targets: list[Target]):
        self.targets = [t for t in targets if t.identity.hue_range is not None]

    def detect(self, frame_bgr: np.ndarray, hsv: np.ndarray | None = None,
               gray: np.ndarray | None = None) -> list[Detection]:
        if hsv is None:
            hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
        if gray is None:
            gray = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
        height, width = hsv.shape[:2]
        found = []
        for target in self.targets:
            mask = _hue_mask(hsv, target.identity)
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if n <= 1:
                continue
            blobs = stats[1:]
            best = int(np.argmax(blobs[:, cv2.CC_STAT_AREA]))
            x, y, w, h, area = (int(v) for v in blobs[best])
            if area < MIN_BAND_AREA_PX or h < MIN_BAND_HEIGHT_PX:
                continue
            # pieces of the same hue near the largest one belong to the same band (a ring seen
            # along the body axis breaks into arcs; an occluder in front splits a strip)
            margin = 0.5 * max(w, h) + 3
            x1, y1, x2, y2 = x, y, x + w, y + h
            for k, (bx, by, bw, bh, barea) in enumerate(blobs):
                if k == best or barea < MIN_PIECE_AREA_PX:
                    continue
                if (bx < x2 + margin and bx + bw > x1 - margin
                        and by < y2 + margin and by + bh > y1 - margin):
                    x1, y1 = min(x1, bx), min(y1, by)
                    x2, y2 = max(x2, bx + bw), max(y2, by + bh)
                    area += int(barea)
            x, y, w, h = int(x1), int(y1), int(x2 - x1), int(y2 - y1)
            clipped = (y <= BORDER_MARGIN_PX or y + h >= height - BORDER_MARGIN_PX
                       or x <= BORDER_MARGIN_PX or x + w >= width - BORDER_MARGIN_PX)
            # the band's vertical extent (a strip in a side view, a ring seen along the body
            # axis: both span D), to a fraction of a pixel from the saturation profile
            length = _vertical_extent(gray, hsv, mask, x, y, w, h)
            found.append(Detection(target.sysid, (x + w / 2.0, y + h / 2.0),
                                   length, target.l0_m, float(area), clipped, "band",
                                   (x, y, w, h)))
        return found


MIN_LUMA_STEP = 12.0


def _vertical_extent(gray: np.ndarray, hsv: np.ndarray, mask: np.ndarray, x: int, y: int,
                     w: int, h: int) -> float:
    """Height of the band to a fraction of a pixel. The hue mask finds the band, but JPEG keeps
    colour at half resolution and smears it by 1-2 rows, so the edges are taken in luma (full
    resolution): the outermost strong luma step near each end of the tallest mask columns.
    Where the band's luma matches its surroundings, half-saturation crossings are used."""
    rows = gray.shape[0]
    roi = mask[y:y + h, x:x + w] > 0
    has = roi.any(axis=0)
    first = np.where(has, roi.argmax(axis=0), h)
    last = np.where(has, h - 1 - roi[::-1].argmax(axis=0), -1)
    extent = last - first + 1
    tall = np.where(extent >= extent.max() - 1)[0] + x
    top, bottom = max(y - 6, 0), min(y + h + 6, rows)
    luma = gray[top:bottom, tall].astype(np.float32).mean(axis=1)
    sat = hsv[top:bottom, tall, 1].astype(np.float32).mean(axis=1)
    y0, y1 = y - top, y + h - top  # the mask's first row and one past its last, in the profile
    top_edge = _edge(luma, y0, +1)
    bottom_edge = _edge(luma, y1, -1)
    if top_edge is None:
        top_edge = _half_crossing(sat, y0, +1)
    if bottom_edge is None:
        bottom_edge = _half_crossing(sat, y1, -1)
    return float(bottom_edge - top_edge) if bottom_edge > top_edge else float(h)


def _edge(profile: np.ndarray, boundary: int, inward: int) -> float | None:
    """The silhouette's edge near the mask's `boundary` (a row-boundary index; `inward` is +1
    at the top, -1 at the bottom): scanning from the outside in, the first row whose luma
    leaves the outside level by a clear step; its partial coverage (anti-aliasing) places the
    edge inside the row. None when no clear step is there."""
    n = len(profile)
    outside = [boundary - inward * k - (0 if inward > 0 else 1) for k in (4, 5)]
    outside = [r for r in outside if 0 <= r < n]
    if not outside:
        return None
    level_out = float(np.mean(profile[outside]))
    first_out = boundary - inward * 3 - (0 if inward > 0 else 1)
    rows = [first_out + inward * k for k in range(7)]
    rows = [r for r in rows if 0 <= r < n]
    deviation = np.abs(profile[rows] - level_out)
    if deviation.size < 2 or deviation.max() < MIN_LUMA_STEP:
        return None
    for k, r in enumerate(rows[:-1]):
        # a clear step that keeps rising inward (JPEG ringing outside is a bump that falls)
        if deviation[k] >= MIN_LUMA_STEP and deviation[k + 1] >= 0.8 * deviation[k]:
            full = max(float(deviation[k + 1]), float(deviation[k]))
            cover = float(deviation[k]) / full if full > 0 else 1.0
            # row r spans [r, r + 1): covered from its inner side by `cover`
            return float(r + (1.0 - cover)) if inward > 0 else float(r + cover)
    return None


def _half_crossing(profile: np.ndarray, boundary: int, inward: int) -> float:
    """Where the saturation profile crosses half its level near `boundary` (row centres at
    k + 0.5); `boundary` itself when it never does."""
    level = 0.5 * float(profile.max())
    k = boundary if inward > 0 else boundary - 1  # the mask's outermost row
    while 0 < k < len(profile) - 1 and profile[k - inward] >= level:
        k -= inward
    outer = k - inward
    if not 0 <= outer < len(profile) or profile[k] <= profile[outer]:
        return float(boundary)
    t = (level - profile[outer]) / (profile[k] - profile[outer])
    return float(outer + 0.5 + inward * float(np.clip(t, 0.0, 1.0)))


class ArucoDetector:
    """ArUco markers of DICT_4X4_50 whose id is a target's aruco_id."""

    def __init__(self, targets: list[Target]):
        self.by_id = {t.identity.aruco_id: t for t in targets if t.identity.aruco_id is not None}
        params = cv2.aruco.DetectorParameters()
        self._detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(ARUCO_DICT),
                                                 params)

    def detect(self, frame_bgr: np.ndarray, gray: np.ndarray | None = None) -> list[Detection]:
        if not self.by_id:
            return []
        if gray is None:
            gray = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        height, width = gray.shape[:2]
        found = []
        for quad, marker in zip(corners, ids.ravel(), strict=True):
            target = self.by_id.get(int(marker))
            if target is None:
                continue
            pts = quad.reshape(4, 2)  # corners clockwise from top-left
            left = float(np.linalg.norm(pts[3] - pts[0]))
            right = float(np.linalg.norm(pts[2] - pts[1]))
            centre = pts.mean(axis=0)
            x, y, w, h = cv2.boundingRect(pts.astype(np.float32))
            clipped = x <= 0 or y <= 0 or x + w >= width or y + h >= height
            found.append(Detection(target.sysid, (float(centre[0]) + 0.5, float(centre[1]) + 0.5),
                                   max(left, right), target.identity.aruco_size_m,
                                   float(cv2.contourArea(pts)), clipped, "aruco", (x, y, w, h)))
        return found


class BlimpDetector:
    """Every target in a frame: band detections first (larger, so finer l_f); ArUco where a
    target has no band or its band was not found."""

    def __init__(self, targets: list[Target]):
        self.band = BandDetector(targets)
        self.aruco = ArucoDetector(targets)
        self.need_aruco = bool(self.aruco.by_id)

    def detect(self, frame_bgr: np.ndarray) -> list[Detection]:
        if frame_bgr is None or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3 \
                or frame_bgr.size == 0:
            return []
        found = {d.sysid: d for d in self.band.detect(frame_bgr)}
        if self.need_aruco and len(found) < len(self.aruco.by_id):
            for det in self.aruco.detect(frame_bgr):
                if det.sysid not in found:
                    found[det.sysid] = det
        return list(found.values())


def targets_for(observer_sysid: int, blimps) -> list[Target]:
    """The targets a blimp's camera looks for: every other blimp of the swarm."""
    return [Target(b.sysid, b.identity, b.l0_m) for b in blimps if b.sysid != observer_sysid]
