"""Visual identity contract between the simulator's camera and the ground station's detector
(both import it from here: blimpspec/).

Every blimp's envelope is a light-grey ellipsoid (length 0.8 m, diameter D = 0.4 m). Around its
middle runs a ring-shaped colour band (0.12 m wide along the body axis) in the blimp's identity
colour: a saturated hue per MAVLink system id (table below: BGR to draw, OpenCV HSV hue range a
detector should accept, hue in [0, 180) and the range may wrap through 0). Optionally an ArUco
marker (cv2.aruco.DICT_4X4_50, id = sysid) is drawn on both sides of the band.

Range from size (paper eq (1) with L0 = D): the band's apparent vertical extent is
l_f = f * D / depth for any yaw of the observed blimp (its cross-section is a circle of diameter D
whatever the heading), up to perspective terms of order (D/2 / depth)^2 and (w/2) / depth.
Visibility: the band is painted on the envelope, so a blimp seen from within a cone about its nose
or tail axis hides it behind its own end cap: half-angle acos(w/2 * d / a^2), about 56 deg at
d = 1.5 m (`hidden_cone_half_angle_rad`). The camera's livery "tinted" (whole envelope in the
identity colour) avoids that; it is not the default contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

ENVELOPE_LENGTH_M = 0.8
ENVELOPE_DIAMETER_M = 0.4          # D: the L0 of eq (1) for the band's vertical extent
BAND_WIDTH_M = 0.12                # along the body axis, centred on the middle
ENVELOPE_BGR = (205, 205, 205)     # light grey (saturation 0: never inside a hue range)
BAND_SATURATION = 255
BAND_VALUE = 225
HUE_HALF_WIDTH = 6                 # accepted hue = identity hue +/- this (OpenCV units)
SAT_MIN = 120                      # a detector should require at least this saturation
VAL_MIN = 80                       # ... and this value
ARUCO_DICT = cv2.aruco.DICT_4X4_50
ARUCO_SIZE_M = 0.10                # marker side [m], centred on the band, on the body's sides

# OpenCV hues (0..179) per system id: 15 apart, so the ranges +/- 6 never overlap.
_HUES = (0, 60, 120, 30, 150, 90, 15, 105, 135, 45, 75, 165)


@dataclass(frozen=True)
class Identity:
    sysid: int
    hue: int                        # OpenCV hue of the band
    hue_range: tuple[int, int]      # (lo, hi) inclusive; lo > hi means it wraps through 0
    bgr: tuple[int, int, int]       # colour to draw the band
    aruco_id: int                   # = sysid


def _bgr_of_hue(hue: int) -> tuple[int, int, int]:
    """The drawn colour: channels kept in [16, 239] (the camera's noise never wraps them)."""
    px = np.array([[[hue, BAND_SATURATION, BAND_VALUE]]], np.uint8)
    b, g, r = (min(max(int(c), 16), 239) for c in cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0])
    return b, g, r


IDENTITIES: dict[int, Identity] = {
    k + 1: Identity(k + 1, h, ((h - HUE_HALF_WIDTH) % 180, (h + HUE_HALF_WIDTH) % 180),
                    _bgr_of_hue(h), k + 1)
    for k, h in enumerate(_HUES)
}


def identity(sysid: int) -> Identity:
    """The identity of a system id (KeyError beyond the table: give that blimp a marker)."""
    return IDENTITIES[sysid]


def hue_range(sysid: int) -> tuple[int, int]:
    """(lo, hi) OpenCV hue range of sysid's band; lo > hi wraps through 0 (red)."""
    return IDENTITIES[sysid].hue_range


def band_visible(view_dir_body: np.ndarray, distance_m: float) -> bool:
    """Whether any of the band shows to a camera at `distance_m` from the blimp's centre in the
    body direction `view_dir_body` (unit, FRD). The end cap hides the band when the silhouette
    plane x = a^2 cos(beta) / distance lies beyond the band's edge."""
    a = ENVELOPE_LENGTH_M / 2
    cos_beta = abs(float(view_dir_body[0]))
    return a * a * cos_beta / distance_m < BAND_WIDTH_M / 2


def expected_length_px(focal_px: float, depth_m: float) -> float:
    """Eq (1) for the band: l_f = f * D / depth."""
    return focal_px * ENVELOPE_DIAMETER_M / depth_m


def hidden_cone_half_angle_rad(distance_m: float) -> float:
    """Half-angle about the body axis (nose or tail) inside which the band is hidden."""
    a = ENVELOPE_LENGTH_M / 2
    c = BAND_WIDTH_M / 2 * distance_m / (a * a)
    return math.acos(min(c, 1.0))
