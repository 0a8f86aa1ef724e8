"""Camera tiles: a blimp's newest camera frame with the ground station's detections drawn on it
(box in the target's identity colour, which blimp, the estimated distance and bearing of its
track, paper eqs (2)-(3)), encoded as JPEG for the page (binary websocket frames or MJPEG).
Runs in a worker thread (cv2 releases the GIL); pure function of its inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

JPEG_QUALITY = 75


@dataclass(frozen=True)
class Mark:
    """One detection to draw: box (x, y, w, h) in frame pixels and its label."""
    sysid: int
    bbox_px: tuple[int, int, int, int]
    distance_m: float | None
    bearing_rad: float | None
    bgr: tuple[int, int, int]
    leader: bool
    clipped: bool


def identity_bgr(hue_range: tuple[int, int] | None) -> tuple[int, int, int]:
    """A display colour for a blimp from its band's OpenCV hue range (grey when none)."""
    if hue_range is None:
        return (200, 200, 200)
    lo, hi = hue_range
    mid = ((lo + hi) / 2.0) if lo <= hi else ((lo + hi + 180) / 2.0) % 180
    px = np.array([[[int(round(mid)) % 180, 230, 255]]], np.uint8)
    b, g, r = (int(c) for c in cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0])
    return b, g, r


def label(mark: Mark) -> str:
    text = f"B{mark.sysid}{' L' if mark.leader else ''}"
    if mark.distance_m is not None and math.isfinite(mark.distance_m):   # the track's
        text += f" {mark.distance_m:.2f}m"
    if mark.bearing_rad is not None and math.isfinite(mark.bearing_rad):
        text += f" {math.degrees(mark.bearing_rad):+.0f}d"
    return text


def draw(frame: np.ndarray, marks: list[Mark], caption: str = "") -> np.ndarray:
    """A copy of frame (BGR) with the marks and a caption drawn on it."""
    img = frame.copy()
    h, w = img.shape[:2]
    scale = max(0.35, min(0.6, w / 640.0))
    cv2.drawMarker(img, (w // 2, h // 2), (255, 255, 255), cv2.MARKER_CROSS, 10, 1)
    for m in marks:
        x, y, bw, bh = (int(v) for v in m.bbox_px)
        thick = 2 if m.leader else 1
        cv2.rectangle(img, (x - 2, y - 2), (x + bw + 1, y + bh + 1), (0, 0, 0), thick + 2)
        cv2.rectangle(img, (x - 2, y - 2), (x + bw + 1, y + bh + 1), m.bgr, thick)
        text = label(m)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        ty = y - 6 if y - 6 - th > 0 else min(h - 2, y + bh + th + 6)
        tx = max(0, min(w - tw - 1, x))
        cv2.rectangle(img, (tx - 1, ty - th - 2), (tx + tw + 1, ty + 3), (0, 0, 0), -1)
        cv2.putText(img, text, (tx, ty), cv2.FONT_HERSHEY_SIMPLEX, scale, m.bgr, 1, cv2.LINE_AA)
    if caption:
        cv2.putText(img, caption, (4, h - 5), cv2.FONT_HERSHEY_SIMPLEX, scale * 0.9,
                    (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, caption, (4, h - 5), cv2.FONT_HERSHEY_SIMPLEX, scale * 0.9,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return img


def encode(frame: np.ndarray, marks: list[Mark], caption: str = "",
           quality: int = JPEG_QUALITY) -> bytes:
    ok, buf = cv2.imencode(".jpg", draw(frame, marks, caption),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def placeholder(text: str, size: tuple[int, int] = (320, 240)) -> bytes:
    """A tile for a camera that sends nothing (yet)."""
    img = np.full((size[1], size[0], 3), 40, np.uint8)
    cv2.putText(img, text, (10, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1,
                cv2.LINE_AA)
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 60])[1].tobytes()
