"""Test frames drawn with OpenCV after the visual identity contract (until sitl.camera renders
them): a light-grey ellipsoid envelope (length 0.8 m, diameter D = 0.4 m) with a 0.12 m colour
band around its middle, seen by a pinhole camera (320x240, 70 deg horizontal field of view).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from groundstation.config import Calibration, default_calibration

LENGTH_M = 0.8
DIAMETER_M = 0.4
BAND_M = 0.12
BACKGROUND_BGR = (96, 104, 100)
ENVELOPE_BGR = (205, 205, 205)
SHIFT = 4  # cv2 fixed-point drawing: 1/16 pixel


def hue_bgr(hue: int) -> tuple[int, int, int]:
    """A saturated BGR colour of OpenCV hue `hue` (0..179)."""
    pixel = np.uint8([[[hue, 230, 220]]])
    b, g, r = cv2.cvtColor(pixel, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def blank(cal: Calibration | None = None, noise_sigma: float = 0.0,
          seed: int = 0) -> np.ndarray:
    cal = cal or default_calibration()
    w, h = cal.image_size_px
    img = np.full((h, w, 3), BACKGROUND_BGR, np.uint8)
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        img = np.clip(img + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    return img


SUPERSAMPLE = 4  # draw at 4x and average down: an anti-aliased, subpixel-exact render


def _pt(i: float, j: float) -> tuple[int, int]:
    """Image coordinates (pixel edges at integers) -> cv2 fixed-point at the supersampled scale
    (cv2 puts pixel centres at integers, hence the half-pixel shift)."""
    k = SUPERSAMPLE
    return (int(round((i * k - 0.5) * (1 << SHIFT))), int(round((j * k - 0.5) * (1 << SHIFT))))


def _axes(a: float, b: float) -> tuple[int, int]:
    k = SUPERSAMPLE
    return int(round(a * k * (1 << SHIFT))), int(round(b * k * (1 << SHIFT)))


def draw_blimp(img: np.ndarray, x_m: float, y_m: float, z_m: float, yaw_rad: float,
               band_bgr: tuple[int, int, int], cal: Calibration | None = None) -> None:
    """Draw a blimp whose centre is at camera coordinates (x right, y down, z forward) and whose
    body axis is yawed by yaw_rad from the viewing direction (0: seen from behind). The
    silhouette and the band are scaled orthographically at the centre's depth."""
    cal = cal or default_calibration()
    f = cal.focal_px
    i0, j0 = cal.principal_point_px
    ic, jc = i0 + f * x_m / z_m, j0 + f * y_m / z_m
    s = f / z_m  # pixels per metre at the blimp
    half_v = s * DIAMETER_M / 2
    half_h = s * math.hypot(LENGTH_M / 2 * math.sin(yaw_rad), DIAMETER_M / 2 * math.cos(yaw_rad))
    h, w = img.shape[:2]
    k = SUPERSAMPLE
    big = cv2.resize(img, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    cv2.ellipse(big, _pt(ic, jc), _axes(half_h, half_v), 0, 0, 360, ENVELOPE_BGR, -1,
                cv2.LINE_8, SHIFT)
    band_half_w = s * BAND_M / 2 * abs(math.sin(yaw_rad))
    if band_half_w >= 1.0:
        # side or three-quarter view: a strip of the envelope's full height
        pts = [(ic + band_half_w * math.cos(a), jc + half_v * math.sin(a))
               for a in np.linspace(-math.pi / 2, 1.5 * math.pi, 65)]
        poly = np.array([_pt(i, j) for i, j in pts], np.int32)
        cv2.fillPoly(big, [poly], band_bgr, cv2.LINE_8, SHIFT)
    else:
        # seen along the body axis: the band is the silhouette's rim, 2 px wide
        rim = 2.0
        cv2.ellipse(big, _pt(ic, jc), _axes(half_h, half_v), 0, 0, 360, band_bgr, -1,
                    cv2.LINE_8, SHIFT)
        cv2.ellipse(big, _pt(ic, jc), _axes(half_h - rim, half_v - rim), 0, 0, 360,
                    ENVELOPE_BGR, -1, cv2.LINE_8, SHIFT)
    img[:] = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


def jpeg(img: np.ndarray, quality: int = 85) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()
