"""The band detector as it was before issue 18 (main e8cdf3b): every mask over the whole frame,
full-frame HSV and grey. Kept as the oracle that groundstation/vision.py's faster detector must
match detection for detection, bit for bit (test_vision_identity.py); not used by the station."""

from __future__ import annotations

import cv2
import numpy as np

from groundstation import vision
from groundstation.vision import (
    BORDER_MARGIN_PX,
    MIN_BAND_AREA_PX,
    MIN_BAND_FILL,
    MIN_BAND_HEIGHT_PX,
    Detection,
    _half_crossing,
    _hue_mask,
    merge_pieces,
)

MIN_LUMA_STEP = 12.0


class BandDetector(vision.BandDetector):
    """The old detection over the whole frame; the targets' table (__init__) is the station's,
    which did not change."""

    def _masks(self, hsv: np.ndarray):
        """(target, mask) for each target whose hue is in the frame."""
        if self._lut is None:
            for target in self.targets:
                yield target, _hue_mask(hsv, target.identity)
            return
        s_min, v_min = self._floor
        strong = cv2.inRange(hsv, (0, s_min, v_min), (255, 255, 255))
        labels = cv2.bitwise_and(cv2.LUT(cv2.extractChannel(hsv, 0), self._lut), strong)
        # which targets are there at all: a quarter of the pixels (every second one of every
        # second row) holds about a quarter of a blob's MIN_BAND_AREA_PX
        present = np.bincount(labels[::2, ::2].ravel(), minlength=len(self.targets) + 1)
        for k, target in enumerate(self.targets, start=1):
            if present[k] >= MIN_BAND_AREA_PX // 4:
                yield target, cv2.inRange(labels, k, k)

    def detect(self, frame_bgr: np.ndarray, hsv: np.ndarray | None = None,
               gray: np.ndarray | None = None) -> list[Detection]:
        if hsv is None:
            hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
        if gray is None:
            gray = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
        height, width = hsv.shape[:2]
        found = []
        for target, mask in self._masks(hsv):
            rx, ry, rw, rh = cv2.boundingRect(mask)  # blobs only in here: label just that
            if rw == 0 or rh == 0:
                continue
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask[ry:ry + rh, rx:rx + rw],
                                                              connectivity=8)
            if n <= 1:
                continue
            blobs = stats[1:].copy()
            blobs[:, cv2.CC_STAT_LEFT] += rx
            blobs[:, cv2.CC_STAT_TOP] += ry
            best = int(np.argmax(blobs[:, cv2.CC_STAT_AREA]))
            x, y, w, h, area = (int(v) for v in blobs[best])
            if area < MIN_BAND_AREA_PX or h < MIN_BAND_HEIGHT_PX:
                continue
            x, y, w, h, area = merge_pieces(blobs.tolist(), best)  # (unchanged since)
            clipped = (y <= BORDER_MARGIN_PX or y + h >= height - BORDER_MARGIN_PX
                       or x <= BORDER_MARGIN_PX or x + w >= width - BORDER_MARGIN_PX)
            # a band seen near the body axis shows as a thin crescent at the rim: neither its
            # height nor its centre is the body's (bearing only, like a clipped one)
            if not target.identity.tinted and area < MIN_BAND_FILL * w * h:
                # a ring (the rim seen along the axis) is symmetric, a crescent is one-sided
                cols = np.count_nonzero(mask[y:y + h, x:x + w], axis=0).astype(np.float64)
                centroid = float((cols * (np.arange(w) + 0.5)).sum() / max(cols.sum(), 1.0))
                if abs(centroid - w / 2.0) > 0.15 * w:
                    clipped = True
            # the band's vertical extent (a strip in a side view, a ring seen along the body
            # axis: both span D), to a fraction of a pixel from the saturation profile
            length = _vertical_extent(gray, hsv, mask, x, y, w, h)
            tinted = target.identity.tinted
            found.append(Detection(target.sysid, (x + w / 2.0, y + h / 2.0),
                                   length, target.l0_m, float(area), clipped,
                                   "silhouette" if tinted else "band", (x, y, w, h),
                                   target.envelope_length_m if tinted else 0.0))
        return found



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
