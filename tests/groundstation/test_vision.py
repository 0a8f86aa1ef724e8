"""Detector + eqs (1)-(3) on frames at known relative poses: frames drawn after the visual
identity contract (tests/groundstation/frames.py), JPEG-compressed as a camera stream would be,
and frames rendered by the simulator's camera (sitl.camera) for both liveries. Bar (issue 5):
distance error <= 5 % at 1.5 m within the field of view."""

from __future__ import annotations

import importlib.util
import math

import cv2
import numpy as np
import pytest

from groundstation.config import Identity, default_calibration, sitl_config
from groundstation.estimate import calibrate, focal_length_px, relative_position
from groundstation.vision import BlimpDetector, Target, targets_for
from tests.groundstation.frames import blank, draw_blimp, hue_bgr, jpeg

CAL = default_calibration()
GREEN = Identity(hue_range=(54, 66))
RED = Identity(hue_range=(174, 6))


def decode(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def test_eq1_focal_length():
    # f = d0 * l0_f / L0
    assert focal_length_px(1.5, 60.0, 0.4) == pytest.approx(225.0)


def test_eq2_eq3_on_an_exact_detection():
    from groundstation.vision import Detection
    # the band 50 px tall, 40 px right of and 10 px below the principal point
    det = Detection(2, (200.0, 130.0), 50.0, 0.4, 500.0, False, "band", (0, 0, 1, 1))
    rel = relative_position(det, CAL)
    assert rel.z_m == pytest.approx(CAL.focal_px * 0.4 / 50.0)
    assert rel.x_m == pytest.approx(0.4 * 40 / 50)
    assert rel.y_m == pytest.approx(0.4 * 10 / 50)
    assert rel.distance_m == pytest.approx(math.hypot(rel.x_m, rel.z_m))
    assert rel.bearing_rad == pytest.approx(math.asin(rel.x_m / rel.distance_m))
    assert rel.bearing_rad == pytest.approx(math.atan(40 / CAL.focal_px))  # target right: > 0


DRAWN_CASES = [
    # (distance [m], bearing [rad], target yaw [rad], jpeg)
    (1.5, 0.0, math.pi / 2, False),     # broadside, centred
    (1.5, 0.4, math.pi / 2, True),      # broadside, to the right, through JPEG
    (1.5, -0.4, 0.6, True),             # three-quarter view, to the left
    (1.5, 0.0, 0.0, True),              # seen from behind (the band is the rim)
    (1.5, 0.2, math.pi, False),         # seen from the front
    (1.0, -0.3, 2.2, True),             # nearer
    (2.5, 0.3, 1.2, True),              # farther
]


@pytest.mark.parametrize("distance,bearing,yaw,compress", DRAWN_CASES)
def test_drawn_frames_distance_within_5_percent(distance, bearing, yaw, compress):
    x, z = distance * math.sin(bearing), distance * math.cos(bearing)
    img = blank(noise_sigma=3.0, seed=int(distance * 10))
    draw_blimp(img, x, 0.1, z, yaw, hue_bgr(60))
    if compress:
        img = decode(jpeg(img))
    dets = BlimpDetector([Target(2, GREEN, 0.4)]).detect(img)
    assert [d.sysid for d in dets] == [2]
    assert not dets[0].clipped
    rel = relative_position(dets[0], CAL)
    assert abs(rel.distance_m - distance) <= 0.05 * distance
    assert abs(rel.bearing_rad - bearing) <= 0.02


def test_two_blimps_are_told_apart_by_hue():
    img = blank(noise_sigma=3.0)
    draw_blimp(img, -0.5, 0.0, 2.0, math.pi / 2, hue_bgr(60))
    draw_blimp(img, 0.6, 0.1, 1.5, math.pi / 2, hue_bgr(0))
    dets = {d.sysid: d for d in BlimpDetector([Target(2, GREEN, 0.4),
                                               Target(3, RED, 0.4)]).detect(img)}
    assert set(dets) == {2, 3}
    assert relative_position(dets[2], CAL).bearing_rad < 0 < relative_position(dets[3],
                                                                               CAL).bearing_rad
    assert relative_position(dets[3], CAL).distance_m < relative_position(dets[2], CAL).distance_m


def test_blimp_at_the_border_is_flagged_clipped():
    img = blank()
    draw_blimp(img, 0.0, 0.0, 1.5, math.pi / 2, hue_bgr(60))
    shifted = np.roll(img, 150, axis=1)  # the band now crosses the right edge
    shifted[:, :140] = blank()[:, :140]
    dets = BlimpDetector([Target(2, GREEN, 0.4)]).detect(shifted)
    assert len(dets) == 1 and dets[0].clipped


BAD_FRAMES = [
    # (what, frame)
    ("none", None),
    ("empty", np.zeros((0, 0, 3), np.uint8)),
    ("grey_2d", np.zeros((240, 320), np.uint8)),
    ("four_channels", np.zeros((240, 320, 4), np.uint8)),
    ("one_pixel", np.zeros((1, 1, 3), np.uint8)),
    ("saturated_noise", np.random.default_rng(1).integers(0, 256, (240, 320, 3), np.uint8)),
]


@pytest.mark.parametrize("what,frame", BAD_FRAMES, ids=[c[0] for c in BAD_FRAMES])
def test_bad_frames_never_raise(what, frame):
    dets = BlimpDetector([Target(2, GREEN, 0.4), Target(3, RED, 0.4)]).detect(frame)
    assert isinstance(dets, list)
    for d in dets:  # whatever noise looks like a band must still give finite numbers
        assert math.isfinite(d.length_px) and d.length_px > 0


def test_aruco_marker_gives_range_from_its_own_size():
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 60)
    img = blank()
    side_m, distance_m = 0.1, 0.5
    side_px = int(round(CAL.focal_px * side_m / distance_m))  # 46 px
    small = cv2.resize(marker, (side_px, side_px), interpolation=cv2.INTER_AREA)
    y0, x0 = 120 - side_px // 2, 160 - side_px // 2
    img[y0 - 6:y0 + side_px + 6, x0 - 6:x0 + side_px + 6] = 255
    img[y0:y0 + side_px, x0:x0 + side_px] = small[:, :, None]
    ident = Identity(aruco_id=7, aruco_size_m=side_m)
    dets = BlimpDetector([Target(7, ident, 0.4)]).detect(img)
    assert len(dets) == 1 and dets[0].method == "aruco"
    assert relative_position(dets[0], CAL).distance_m == pytest.approx(distance_m, rel=0.05)


def test_calibrate_recovers_the_focal_length():
    frames = []
    for k in range(5):
        img = blank(noise_sigma=3.0, seed=k)
        draw_blimp(img, 0.02 * k, 0.0, 1.5, math.pi / 2, hue_bgr(60))
        frames.append(BlimpDetector([Target(2, GREEN, 0.4)]).detect(decode(jpeg(img))))
    result = calibrate(frames, 2, d0_m=1.5)
    assert result.frames_used == 5
    assert result.focal_px == pytest.approx(CAL.focal_px, rel=0.03)


def test_calibrate_without_sightings_says_so():
    with pytest.raises(ValueError, match="not seen"):
        calibrate([[], []], 2, d0_m=1.5)


# -- the simulator's camera ---------------------------------------------------------------------

HAVE_SITL_CAMERA = importlib.util.find_spec("sitl.camera") is not None


def sim_frame(livery: str, distance: float, bearing: float, yaw_rel: float,
              height_m: float = 0.05) -> np.ndarray:
    from sitl.camera import Cameras
    from sitl.frames import euler_to_quat, quat_to_rotmat
    from sitl.params import CameraParams

    params = CameraParams()
    cams = Cameras(params, 2, np.random.default_rng(3), [1, 2], livery)
    observer = np.array([5.0, 4.0, -1.2])
    camera = observer + np.array(params.position_m)
    target = camera + [distance * math.cos(bearing), distance * math.sin(bearing), height_m]
    yaw = np.array([0.0, bearing + yaw_rel])
    cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
        np.zeros(2), np.zeros(2), yaw)))
    return cams.frames[0].copy()


SIM_CASES = [
    # (livery, distance, bearing, angle between the line of sight and the target's body axis)
    ("tinted", 1.5, 0.0, 0.0),          # following right behind: the usual view
    ("tinted", 1.5, 0.3, 0.0),          # behind, off to the right
    ("tinted", 1.5, -0.4, math.radians(40)),
    ("tinted", 1.5, 0.0, math.pi / 2),  # broadside
    ("tinted", 1.5, 0.2, math.pi),      # nose on
    ("tinted", 2.5, -0.2, 0.3),
    ("band", 1.5, 0.0, math.pi / 2),    # broadside: the whole band shows
    ("band", 1.5, 0.25, math.radians(60)),
    ("band", 1.5, -0.25, math.radians(120)),
    ("band", 2.0, 0.1, math.radians(100)),
]


@pytest.mark.skipif(not HAVE_SITL_CAMERA, reason="sitl.camera (the simulator's renderer) missing")
@pytest.mark.parametrize("livery,distance,bearing,yaw_rel", SIM_CASES)
def test_sim_frames_distance_within_5_percent(livery, distance, bearing, yaw_rel):
    cfg = sitl_config(2, tinted=livery == "tinted")
    frame = sim_frame(livery, distance, bearing, yaw_rel)
    dets = BlimpDetector(targets_for(1, cfg.blimps)).detect(frame)
    assert [d.sysid for d in dets] == [2]
    rel = relative_position(dets[0], cfg.blimp(1).calibration)
    assert abs(rel.distance_m - distance) <= 0.05 * distance
    # the outline (tinted) and the visible band are off the centre in oblique views
    assert abs(rel.bearing_rad - bearing) <= (0.04 if livery == "tinted" else 0.06)


@pytest.mark.skipif(not HAVE_SITL_CAMERA, reason="sitl.camera (the simulator's renderer) missing")
def test_sim_band_seen_near_the_axis_is_bearing_only():
    # 15 deg off the tail: the band is a crescent at the rim; its height is not the range
    cfg = sitl_config(2)
    dets = BlimpDetector(targets_for(1, cfg.blimps)).detect(
        sim_frame("band", 1.5, 0.0, math.radians(15)))
    assert len(dets) == 1 and dets[0].clipped


