"""The nose camera against paper eq (1) and the visual identity contract (blimpspec/identity.py):
the band's vertical extent l_f = f * D / depth at several distances, bearings and headings, its
centre on the pinhole projection (eqs 2-3), occlusion by a nearer blimp, the field-of-view edges,
the band hidden end-on, image noise, the identity table and the optional ArUco marker.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from blimpspec import identity as ident
from sitl.camera import Cameras
from sitl.frames import euler_to_quat, quat_to_rotmat
from sitl.params import CameraParams

CAM = CameraParams()
HEIGHT_M = 1.2
R_M = ident.ENVELOPE_DIAMETER_M / 2
HALF_W_M = ident.BAND_WIDTH_M / 2


def render(targets, params=CAM, livery="band", seed=0):
    """Blimp 1 (sysid 1) looks north from (0, 0, -1.2); targets are (distance from its camera
    [m], bearing [rad], angle between the target's axis and the line of sight [rad]) for sysids
    2, 3, ... Returns (frame of blimp 1, cameras, depths of the targets)."""
    n = 1 + len(targets)
    cams = Cameras(params, n, np.random.default_rng(seed), livery=livery)
    cam_x = params.position_m[0]
    p = np.zeros((n, 3))
    p[:, 2] = -HEIGHT_M
    yaw = np.zeros(n)
    depths = []
    for k, (d, bearing, gamma) in enumerate(targets, start=1):
        p[k, 0] = cam_x + d * math.cos(bearing)
        p[k, 1] = d * math.sin(bearing)
        yaw[k] = bearing + gamma
        depths.append(d * math.cos(bearing))
    rot = quat_to_rotmat(euler_to_quat(np.zeros(n), np.zeros(n), yaw))
    cams.render(p, rot)
    return cams.frames[0].copy(), cams, depths


def band_mask(frame, sysid):
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    lo, hi = ident.hue_range(sysid)
    lim = ((lo, ident.SAT_MIN, ident.VAL_MIN), (hi, 255, 255))
    if lo <= hi:
        return cv2.inRange(hsv, *lim)
    return cv2.inRange(hsv, (lo, ident.SAT_MIN, ident.VAL_MIN), (179, 255, 255)) | \
        cv2.inRange(hsv, (0, ident.SAT_MIN, ident.VAL_MIN), (hi, 255, 255))


def vertical_extent_px(mask) -> int:
    rows = np.nonzero(mask.any(axis=1))[0]
    return int(rows.max() - rows.min() + 1) if len(rows) else 0


@pytest.mark.parametrize("distance_m,bearing_deg,gamma_deg", [
    (1.0, 0.0, 90.0),     # close, straight ahead, seen from the side
    (1.5, 0.0, 90.0),     # the paper's d_setpoint
    (1.5, 20.0, 90.0),    # off to the right
    (1.5, -20.0, 70.0),   # off to the left, turned 20 deg towards the camera
    (2.5, 10.0, 120.0),   # turned away
    (4.0, -15.0, 90.0),   # far
    (2.0, 0.0, 65.0),     # near the edge of the hidden cone (56 deg at 1.5 m, 47 at 2 m)
])
def test_band_length_follows_eq1(distance_m, bearing_deg, gamma_deg):
    frame, cams, (depth,) = render([(distance_m, math.radians(bearing_deg),
                                     math.radians(gamma_deg))])
    measured = vertical_extent_px(band_mask(frame, 2))
    expected = ident.expected_length_px(cams.focal_px, depth)       # eq (1): f * D / depth
    # Perspective makes the limb and the band's near edge a little larger than the weak-
    # perspective eq (1): relative (R/z)^2 / 2 for the limb, plus (w/2) |cos a| / z for the edge
    # nearer along the optical axis (a: target axis to optical axis), plus 1 px of pixel grid.
    axis_to_optical = math.radians(bearing_deg + gamma_deg)
    rel = (R_M / depth) ** 2 / 2 + HALF_W_M * abs(math.cos(axis_to_optical)) / depth
    assert expected - 1.0 <= measured <= expected * (1 + rel) + 1.0


@pytest.mark.parametrize("distance_m,bearing_deg", [
    (1.5, 0.0),     # at the principal point
    (2.0, 15.0),    # right of it
    (3.0, -25.0),   # left of it
])
def test_band_centre_is_the_pinhole_projection(distance_m, bearing_deg):
    b = math.radians(bearing_deg)
    frame, cams, (depth,) = render([(distance_m, b, math.radians(90.0))])
    m = cv2.moments(band_mask(frame, 2), binaryImage=True)
    i_px = m["m10"] / m["m00"] + 0.5          # pixel edges at integers
    j_px = m["m01"] / m["m00"] + 0.5
    x_m = distance_m * math.sin(b)
    # Eqs (2)-(3) inverted: i - i0 = f x / z, j - j0 = f y / z (target at the camera's height).
    assert abs(i_px - (CAM.width_px / 2 + cams.focal_px * x_m / depth)) < 1.0
    assert abs(j_px - CAM.height_px / 2) < 1.0


def test_nearer_blimp_hides_farther_band():
    side = math.radians(90.0)
    alone, _, _ = render([(3.0, 0.0, side)])
    hidden, _, _ = render([(1.5, 0.0, side), (3.0, 0.0, side)])
    same_listed_far_first, _, _ = render([(3.0, 0.0, side), (1.5, 0.0, side)])
    assert band_mask(alone, 2).sum() > 0
    # Straight behind a nearer envelope (angular height 0.2/1.5 > 0.2/3): nothing of it shows.
    assert band_mask(hidden, 3).sum() == 0
    assert band_mask(same_listed_far_first, 2).sum() == 0     # painter's order is by depth
    assert band_mask(hidden, 2).sum() > 0
    # Shifted sideways to the nearer one's silhouette edge (0.4 m at 1.5 m): half hidden.
    b = math.atan2(0.8, 3.0)
    part, _, _ = render([(1.5, 0.0, side), (3.0 / math.cos(b), b, side)])
    full, _, _ = render([(3.0 / math.cos(b), b, side)])
    visible, unoccluded = band_mask(part, 3).sum(), band_mask(full, 2).sum()
    assert 0 < visible < 0.9 * unoccluded


def test_field_of_view_edges():
    half_fov = CAM.hfov_rad / 2
    d = 2.5
    radius = math.asin(ident.ENVELOPE_LENGTH_M / 2 / d)       # angular radius, any heading
    # Just inside: the whole band is in the image, not touching the borders.
    inside, _, _ = render([(d, half_fov - radius - 0.02, math.radians(90.0))])
    cols = np.nonzero(band_mask(inside, 2).any(axis=0))[0]
    assert len(cols) and cols.max() < CAM.width_px - 1
    # Centred on the edge of the field of view: cut by the border.
    edge, _, _ = render([(d, half_fov, math.radians(90.0))])
    cols = np.nonzero(band_mask(edge, 2).any(axis=0))[0]
    assert len(cols) and cols.max() == CAM.width_px - 1
    # Beyond the field of view by more than its angular radius: nothing.
    outside, _, _ = render([(d, -(half_fov + radius + 0.02), math.radians(90.0))])
    assert band_mask(outside, 2).sum() == 0
    # Behind the camera: nothing, and no crash.
    behind, _, _ = render([(2.0, math.pi, math.radians(90.0))])
    assert band_mask(behind, 2).sum() == 0


def test_band_hidden_inside_the_end_on_cone():
    d = 1.5
    cone = ident.hidden_cone_half_angle_rad(d)
    assert math.radians(50) < cone < math.radians(60)         # about 56 deg at 1.5 m
    tail_on, _, _ = render([(d, 0.0, 0.0)])                   # looking at its tail
    assert band_mask(tail_on, 2).sum() == 0
    assert (cv2.inRange(tail_on, (190, 190, 190), (220, 220, 220)) > 0).sum() > 500
    seen, _, _ = render([(d, 0.0, cone + math.radians(10))])
    assert band_mask(seen, 2).sum() > 0
    # The tinted livery (whole envelope in the identity colour) shows from any direction, and its
    # vertical extent still follows eq (1) (the envelope's cross-section is D whatever the yaw).
    tinted, cams, (depth,) = render([(d, 0.0, 0.0)], livery="tinted")
    expected = ident.expected_length_px(cams.focal_px, depth - ident.ENVELOPE_LENGTH_M / 2 * 0.73)
    measured = vertical_extent_px(band_mask(tinted, 2))
    assert measured > ident.expected_length_px(cams.focal_px, depth) and measured < expected + 2


def test_image_noise_statistics():
    frame, _, _ = render([], params=replace(CAM, noise_sigma=4.0))
    wall = frame[:60].reshape(-1, 3).astype(float)   # top rows: wall (camera level, no blimps)
    assert np.all(np.abs(wall.mean(axis=0) - np.array(CAM.wall_bgr)) < 0.2)
    assert np.all(np.abs(wall.std(axis=0) / 4.0 - 1) < 0.05)
    clean, _, _ = render([], params=replace(CAM, noise_sigma=0.0))
    assert np.all(clean[:60] == np.array(CAM.wall_bgr, np.uint8))
    assert np.all(clean[-60:] == np.array(CAM.floor_bgr, np.uint8))


def test_identity_table_hues_are_distinct_and_inside_their_ranges():
    assert len(ident.IDENTITIES) >= 10
    for k, entry in ident.IDENTITIES.items():
        px = np.array([[entry.bgr]], np.uint8)
        h, s, v = cv2.cvtColor(px, cv2.COLOR_BGR2HSV)[0, 0]
        for other in ident.IDENTITIES.values():
            lo, hi = other.hue_range
            inside = lo <= h <= hi if lo <= hi else (h >= lo or h <= hi)
            assert inside == (other.sysid == k)
        assert s >= ident.SAT_MIN and v >= ident.VAL_MIN
    grey = cv2.cvtColor(np.array([[ident.ENVELOPE_BGR]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0]
    assert grey[1] < ident.SAT_MIN                   # the envelope never passes a band mask


def test_aruco_marker_on_the_band_is_detected():
    frame, _, _ = render([(1.0, 0.0, math.radians(90.0))], params=replace(CAM, aruco=True))
    dic = cv2.aruco.getPredefinedDictionary(ident.ARUCO_DICT)
    corners, ids, _ = cv2.aruco.ArucoDetector(dic).detectMarkers(frame)
    assert ids is not None and 2 in ids.ravel().tolist()


def test_random_poses_never_break_the_renderer():
    # Seeded random swarms: overlapping hulls, blimps behind, beside and inside cameras, any
    # attitude. Rendering must not fail, and without noise every pixel is one of the colours the
    # contract draws (nothing half-drawn, nothing from uninitialised memory).
    rng = np.random.default_rng(123)
    cams = Cameras(replace(CAM, noise_sigma=0.0), 6, np.random.default_rng(0))
    allowed = {tuple(CAM.wall_bgr), tuple(CAM.floor_bgr), tuple(ident.ENVELOPE_BGR)}
    allowed |= {ident.IDENTITIES[k].bgr for k in range(1, 7)}
    seen = set()
    for _ in range(100):
        p = rng.uniform(-2.0, 2.0, (6, 3))
        q = rng.normal(size=(6, 4))
        rot = quat_to_rotmat(q / np.linalg.norm(q, axis=1, keepdims=True))
        cams.render(p, rot)
        f = cams.frames.reshape(-1, 3).astype(np.int32)
        seen |= set(np.unique(f[:, 0] | f[:, 1] << 8 | f[:, 2] << 16).tolist())
    assert seen <= {b | g << 8 | r << 16 for b, g, r in allowed}
    assert len(seen) > 4                 # blimps and bands were drawn, not only the room
