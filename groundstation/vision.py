"""Find the other blimps in one camera frame: centre (i, j) and apparent length l_f in pixels,
the inputs of paper eqs (2)-(3). Colour band: HSV threshold + contours, l_f is the band's
vertical extent (= f * D / depth for any yaw, visual identity contract). ArUco (DICT_4X4_50,
id = sysid): l_f is the marker's vertical side, with its own physical size as L0.
"""

from __future__ import annotations

import struct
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
MIN_BAND_FILL = 0.2          # band area / bounding box below this: a crescent
EDGE_ROWS = 6                # rows above and below a blob's mask that its edge refinement reads


@dataclass(frozen=True)
class Target:
    """A blimp to look for: its system id, identity and the real size behind l_f (L0)."""
    sysid: int
    identity: Identity
    l0_m: float
    envelope_length_m: float = 0.8


@dataclass(frozen=True)
class Detection:
    sysid: int
    centre_px: tuple[float, float]      # (i, j): column, row; pixel edges at integers
    length_px: float                    # l_f: apparent vertical length of the reference
    reference_m: float                  # the real length behind l_f (L0)
    area_px: float
    clipped: bool                       # touches the border: bearing usable, l_f is not
    method: str                         # "band", "silhouette" (tinted envelope) or "aruco"
    bbox_px: tuple[int, int, int, int]  # x, y, w, h (for drawing)
    body_length_m: float = 0.0          # silhouette: the envelope's length (for eq 2's
                                        # perspective correction in estimate.py)


def _hues(hue_range: tuple[int, int]) -> np.ndarray:
    """The hues (0..179) of an inclusive range that wraps through 0 when lo > hi."""
    lo, hi = hue_range
    return np.arange(lo, hi + 1) if lo <= hi else np.r_[np.arange(lo, 180), np.arange(0, hi + 1)]


def _hue_mask(hsv: np.ndarray, identity: Identity) -> np.ndarray:
    lo, hi = identity.hue_range
    s, v = identity.sat_min, identity.val_min
    if lo <= hi:
        return cv2.inRange(hsv, (lo, s, v), (hi, 255, 255))
    return cv2.bitwise_or(cv2.inRange(hsv, (lo, s, v), (179, 255, 255)),
                          cv2.inRange(hsv, (0, s, v), (hi, 255, 255)))


def strong_table(sat_min: int, val_min: int) -> np.ndarray | None:
    """t[V] such that a pixel's HSV has S >= sat_min and V >= val_min exactly when
    t[max(B, G, R)] > min(B, G, R). OpenCV's 8-bit saturation is a rising function of V and
    max - min alone, so this holds for every colour (tests/groundstation/test_vision_identity.py
    checks all 2^24); t is read off OpenCV's own conversion. None when the floors are so low
    that a grey pixel passes (no cheap test then)."""
    v = np.arange(256)
    diff = np.arange(256)
    # row V, column d: the colour (B, G, R) = (V, V - d, V - d) for d <= V
    low = np.clip(v[:, None] - diff[None, :], 0, 255).astype(np.uint8)
    img = np.stack([np.broadcast_to(v[:, None], (256, 256)).astype(np.uint8), low, low], axis=2)
    sat = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[:, :, 1].astype(np.int32)
    passes = (sat >= sat_min) & (diff[None, :] <= v[:, None]) & (v[:, None] >= val_min)
    first = np.where(passes.any(axis=1), passes.argmax(axis=1), 256)  # least max - min per V
    if (first == 0).any():
        return None
    # min <= V - first  <=>  V - first + 1 > min; 0 where nothing passes (0 > min never holds)
    return np.where(first <= 255, v - first + 1, 0).astype(np.uint8)


class BandDetector:
    """Colour band detector: the largest blob of a blimp's hue and the pieces near it.

    Only pixels with the saturation and value floors can be in any mask. A cheap pass over the
    frame (channel max and min, one table lookup: `strong_table`) finds exactly those, and the
    HSV conversion, the masks and the blobs are computed on their bounding box (with the 6 rows
    above and below that the edge refinement reads): the same pixels and the same arithmetic
    as on the whole frame, so the same detections, at a fraction of the cost."""

    def __init__(self, targets: list[Target]):
        self.targets = [t for t in targets if t.identity.hue_range is not None]
        # One pass for all targets when their hue ranges are disjoint and share the saturation
        # and value floors (the simulator's table): a hue -> target lookup table, then a
        # histogram says which targets are in the frame at all; only those get a mask.
        self._lut: np.ndarray | None = None
        floors = {(t.identity.sat_min, t.identity.val_min) for t in self.targets}
        if self.targets and len(self.targets) < 255 and len(floors) == 1:
            lut = np.zeros(256, np.uint8)
            disjoint = True
            for k, t in enumerate(self.targets, start=1):
                hues = _hues(t.identity.hue_range)
                disjoint &= not lut[hues].any()
                lut[hues] = k
            if disjoint:
                self._lut = lut
                self._floor = next(iter(floors))
        # the lowest floors of all targets: a pixel below them is in no mask
        self._strong = (strong_table(min(t.identity.sat_min for t in self.targets),
                                     min(t.identity.val_min for t in self.targets))
                        if self.targets else None)

    def _region(self, frame_bgr: np.ndarray):
        """((x, y, w, h), map): the bounding box of every pixel at or above the lowest floors
        and a map of those pixels (nonzero there; None where the floors admit grey: then the
        box is the whole frame). None when there is no such pixel."""
        if self._strong is None:
            return (0, 0, frame_bgr.shape[1], frame_bgr.shape[0]), None
        b, g, r = cv2.split(frame_bgr)
        strong = cv2.subtract(cv2.LUT(cv2.max(cv2.max(b, g), r), self._strong),
                              cv2.min(cv2.min(b, g), r))
        box = cv2.boundingRect(strong)
        return (box, strong) if box[2] > 0 else None

    def _masks(self, hsv: np.ndarray, strong: np.ndarray | None, oy: int, ox: int):
        """(target, mask) for each target whose hue is in the frame; hsv is the frame's crop
        from row oy, column ox, strong the same crop of _region's map (the masks are the
        crop's)."""
        if self._lut is None:
            for target in self.targets:
                yield target, _hue_mask(hsv, target.identity)
            return
        if strong is None:
            s_min, v_min = self._floor
            strong = cv2.inRange(hsv, (0, s_min, v_min), (255, 255, 255))
        else:  # one floor for all targets, the lowest: _region's map is that inRange's
            strong = cv2.threshold(strong, 0, 255, cv2.THRESH_BINARY)[1]
        labels = cv2.bitwise_and(cv2.LUT(cv2.extractChannel(hsv, 0), self._lut), strong)
        # which targets are there at all: a quarter of the pixels (every second one of every
        # second row of the frame, so in the crop from an even frame row and column) holds
        # about a quarter of a blob's MIN_BAND_AREA_PX
        present = np.bincount(labels[oy % 2::2, ox % 2::2].ravel(),
                              minlength=len(self.targets) + 1)
        for k, target in enumerate(self.targets, start=1):
            if present[k] >= MIN_BAND_AREA_PX // 4:
                yield target, cv2.inRange(labels, k, k)

    def detect(self, frame_bgr: np.ndarray) -> list[Detection]:
        found = self._region(frame_bgr) if self.targets else None
        if found is None:
            return []
        (rx, ry, rw, rh), strong = found
        height, width = frame_bgr.shape[:2]
        # the crop: the region, and the rows _vertical_extent reads above and below a blob
        ox, oy = rx, max(ry - EDGE_ROWS, 0)
        y_end = min(ry + rh + EDGE_ROWS, height)
        crop = frame_bgr[oy:y_end, ox:rx + rw]
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        if strong is not None:
            strong = strong[oy:y_end, ox:rx + rw]
        found = []
        for target, mask in self._masks(hsv, strong, oy, ox):
            rx, ry, rw, rh = cv2.boundingRect(mask)  # blobs only in here: label just that
            if rw == 0 or rh == 0:
                continue
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask[ry:ry + rh, rx:rx + rw],
                                                              connectivity=8)
            if n <= 1:
                continue
            dx, dy = rx + ox, ry + oy
            blobs = [(bx + dx, by + dy, bw, bh, barea)
                     for bx, by, bw, bh, barea in stats[1:].tolist()]
            areas = [b[4] for b in blobs]
            best = areas.index(max(areas))  # the first largest, as np.argmax
            x, y, w, h, area = blobs[best]
            if area < MIN_BAND_AREA_PX or h < MIN_BAND_HEIGHT_PX:
                continue
            x, y, w, h, area = merge_pieces(blobs, best)
            clipped = (y <= BORDER_MARGIN_PX or y + h >= height - BORDER_MARGIN_PX
                       or x <= BORDER_MARGIN_PX or x + w >= width - BORDER_MARGIN_PX)
            box = mask[y - oy:y - oy + h, x - ox:x - ox + w]
            # a band seen near the body axis shows as a thin crescent at the rim: neither its
            # height nor its centre is the body's (bearing only, like a clipped one)
            if not target.identity.tinted and area < MIN_BAND_FILL * w * h:
                # a ring (the rim seen along the axis) is symmetric, a crescent is one-sided
                cols = np.count_nonzero(box, axis=0).astype(np.float64)
                centroid = float((cols * (np.arange(w) + 0.5)).sum() / max(cols.sum(), 1.0))
                if abs(centroid - w / 2.0) > 0.15 * w:
                    clipped = True
            # the band's vertical extent (a strip in a side view, a ring seen along the body
            # axis: both span D), to a fraction of a pixel from the saturation profile
            top, bottom = max(y - EDGE_ROWS, 0), min(y + h + EDGE_ROWS, height)
            length = _vertical_extent(crop[top - oy:bottom - oy, x - ox:x - ox + w],
                                      hsv[top - oy:bottom - oy, x - ox:x - ox + w], box,
                                      y - top, h)
            tinted = target.identity.tinted
            found.append(Detection(target.sysid, (x + w / 2.0, y + h / 2.0),
                                   length, target.l0_m, float(area), clipped,
                                   "silhouette" if tinted else "band", (x, y, w, h),
                                   target.envelope_length_m if tinted else 0.0))
        return found


def merge_pieces(blobs: list[tuple[int, int, int, int, int]], best: int):
    """(x, y, w, h, area) of the band whose largest blob is blobs[best] (x, y, w, h, area each):
    pieces of the same hue near it belong to the same band (a ring seen along the body axis
    breaks into arcs; an occluder in front splits a strip)."""
    x, y, w, h, area = blobs[best]
    margin = 0.5 * max(w, h) + 3
    x1, y1, x2, y2 = x, y, x + w, y + h
    for k, (bx, by, bw, bh, barea) in enumerate(blobs):
        if k == best or barea < MIN_PIECE_AREA_PX:
            continue
        if (bx < x2 + margin and bx + bw > x1 - margin
                and by < y2 + margin and by + bh > y1 - margin):
            x1, y1 = min(x1, bx), min(y1, by)
            x2, y2 = max(x2, bx + bw), max(y2, by + bh)
            area += barea
    return x1, y1, x2 - x1, y2 - y1, area


MIN_LUMA_STEP = 12.0


def _vertical_extent(bgr: np.ndarray, hsv: np.ndarray, box: np.ndarray, y0: int,
                     h: int) -> float:
    """Height of the band to a fraction of a pixel. The hue mask finds the band, but JPEG keeps
    colour at half resolution and smears it by 1-2 rows, so the edges are taken in luma (full
    resolution): the outermost strong luma step near each end of the tallest mask columns.
    Where the band's luma matches its surroundings, half-saturation crossings are used.
    bgr and hsv: the band's columns, from up to EDGE_ROWS above the mask (its row y0) to as
    many below; box: the mask over the band's bounding box (h rows)."""
    has = box.any(axis=0)
    first = np.where(has, box.argmax(axis=0), h)   # the mask is 0 or 255
    last = np.where(has, h - 1 - box[::-1].argmax(axis=0), -1)
    extent = last - first + 1
    tall = np.flatnonzero(extent >= extent.max() - 1)
    # the mean over the tall columns, as ndarray.mean does it in float32 (sum, then divide)
    n = len(tall)
    luma = np.add.reduce(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[:, tall].astype(np.float32),
                         axis=1) / n
    y1 = y0 + h  # the mask's first row and one past its last, in the profile
    profile = luma.tolist()
    top_edge = _edge(profile, y0, +1)
    bottom_edge = _edge(profile, y1, -1)
    if top_edge is None or bottom_edge is None:  # the saturation profile, only when needed
        sat = np.add.reduce(hsv[:, tall, 1].astype(np.float32), axis=1) / n
        if top_edge is None:
            top_edge = _half_crossing(sat, y0, +1)
        if bottom_edge is None:
            bottom_edge = _half_crossing(sat, y1, -1)
    return float(bottom_edge - top_edge) if bottom_edge > top_edge else float(h)


def _f32(values: list[float]) -> tuple[float, ...]:
    """Each value rounded to float32 (to nearest, as numpy's float32 arithmetic rounds)."""
    return struct.unpack(f"{len(values)}f", struct.pack(f"{len(values)}f", *values))


F32_RISE = _f32([0.8])[0]   # 0.8 as numpy's float32 arithmetic sees it


def _edge(profile: list[float], boundary: int, inward: int) -> float | None:
    """The silhouette's edge near the mask's `boundary` (a row-boundary index; `inward` is +1
    at the top, -1 at the bottom): scanning from the outside in, the first row whose luma
    leaves the outside level by a clear step; its partial coverage (anti-aliasing) places the
    edge inside the row. None when no clear step is there. The profile holds float32 values;
    the arithmetic is numpy's float32 arithmetic on them (the outside level is their float32
    mean), each step rounded to float32: a sum or difference of two of them and a product by
    F32_RISE are exact in a Python float, so rounding that once gives numpy's result."""
    n = len(profile)
    if inward > 0:
        outside, first_out = (boundary - 4, boundary - 5), boundary - 3
    else:
        outside, first_out = (boundary + 3, boundary + 4), boundary + 2
    outside = [r for r in outside if 0 <= r < n]
    if not outside:
        return None
    level_out = (profile[outside[0]] if len(outside) == 1
                 else _f32([profile[outside[0]] + profile[outside[1]]])[0] / 2)
    rows = [r for r in range(first_out, first_out + 7 * inward, inward) if 0 <= r < n]
    if len(rows) < 2:
        return None
    deviation = [abs(v) for v in _f32([profile[r] - level_out for r in rows])]
    if max(deviation) < MIN_LUMA_STEP:
        return None
    rising = _f32([F32_RISE * d for d in deviation])
    for k, r in enumerate(rows[:-1]):
        # a clear step that keeps rising inward (JPEG ringing outside is a bump that falls)
        if deviation[k] >= MIN_LUMA_STEP and deviation[k + 1] >= rising[k]:
            full = max(deviation[k + 1], deviation[k])
            cover = deviation[k] / full if full > 0 else 1.0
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
    target's band was not found: every frame for targets known only by a marker, every
    `aruco_every`-th frame for targets that also have a band (ArUco costs about a band pass)."""

    def __init__(self, targets: list[Target], aruco_every: int = 4):
        self.band = BandDetector(targets)
        self.aruco = ArucoDetector(targets)
        self.marker_only = {t.sysid for t in targets
                            if t.identity.hue_range is None and t.identity.aruco_id is not None}
        self.with_marker = {t.sysid for t in targets if t.identity.aruco_id is not None}
        self.aruco_every = max(1, aruco_every)
        self.frames = 0

    def detect(self, frame_bgr: np.ndarray) -> list[Detection]:
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim != 3 \
                or frame_bgr.shape[2] != 3 or frame_bgr.size == 0 or frame_bgr.dtype != np.uint8:
            return []
        self.frames += 1
        found = {d.sysid: d for d in self.band.detect(frame_bgr)}
        unseen = self.with_marker - found.keys()
        if unseen and (unseen & self.marker_only or self.frames % self.aruco_every == 0):
            for det in self.aruco.detect(frame_bgr):
                if det.sysid not in found:
                    found[det.sysid] = det
        return list(found.values())


def targets_for(observer_sysid: int, blimps) -> list[Target]:
    """The targets a blimp's camera looks for: every other blimp of the swarm."""
    return [Target(b.sysid, b.identity, b.l0_m, b.envelope_length_m) for b in blimps
            if b.sysid != observer_sysid]
