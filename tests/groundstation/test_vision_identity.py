"""The band detector computes its masks on the bounding box of the pixels at or above the
saturation and value floors (issue 18); it must give exactly the detections of the full-frame
detector it replaced (tests/groundstation/vision_reference.py), bit for bit, since the lockstep
experiment's recorded campaigns run it. Checked here: the cheap test that finds those pixels is
exact for every colour, OpenCV converts a crop as it converts the frame, and the detections are
equal on simulator frames, drawn frames, their JPEG versions and random clutter."""

from __future__ import annotations

import importlib.util
import math

import cv2
import numpy as np
import pytest

from groundstation.config import Identity, sitl_config
from groundstation.vision import BandDetector, Target, strong_table, targets_for
from tests.groundstation import vision_reference
from tests.groundstation.frames import blank, draw_blimp, hue_bgr

HAVE_SITL_CAMERA = importlib.util.find_spec("sitl.camera") is not None


def every_colour() -> np.ndarray:
    """All 2^24 BGR colours as one 4096 x 4096 image."""
    c = np.arange(256, dtype=np.uint8)
    b, g, r = np.meshgrid(c, c, c, indexing="ij")
    return np.stack([b, g, r], axis=-1).reshape(4096, 4096, 3)


@pytest.mark.parametrize("sat_min,val_min", [
    (120, 80),   # the simulator's identity table (blimpspec)
    (110, 60),   # Identity's defaults
    (1, 0),      # the lowest floors that still refuse grey
    (255, 255),  # only pure, full colours
])
def test_strong_table_finds_exactly_the_pixels_at_the_floors(sat_min, val_min):
    img = every_colour()
    want = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), (0, sat_min, val_min),
                       (255, 255, 255)) > 0
    b, g, r = cv2.split(img)
    t = strong_table(sat_min, val_min)
    got = cv2.subtract(cv2.LUT(cv2.max(cv2.max(b, g), r), t), cv2.min(cv2.min(b, g), r)) > 0
    assert np.array_equal(got, want)


def test_floors_that_admit_grey_have_no_table():
    # saturation 0 passes: every pixel of the frame may be in a mask
    assert strong_table(0, 50) is None


def test_a_crop_converts_as_the_frame_does():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    for _ in range(300):
        x0, y0 = int(rng.integers(0, 320)), int(rng.integers(0, 240))
        x1, y1 = int(rng.integers(x0 + 1, 321)), int(rng.integers(y0 + 1, 241))
        crop = frame[y0:y1, x0:x1]
        assert np.array_equal(cv2.cvtColor(crop, cv2.COLOR_BGR2HSV), hsv[y0:y1, x0:x1])
        assert np.array_equal(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), gray[y0:y1, x0:x1])


def sim_frames(count: int, n: int, livery: str, seed: int) -> list[np.ndarray]:
    """Blimp 1's camera with n - 1 others at random poses 0.6-4 m ahead."""
    from sitl.camera import Cameras
    from sitl.frames import euler_to_quat, quat_to_rotmat
    from sitl.params import CameraParams

    rng = np.random.default_rng(seed)
    cams = Cameras(CameraParams(), n, rng, list(range(1, n + 1)), livery)
    out = []
    for _ in range(count):
        p = np.zeros((n, 3))
        p[0] = [5.0, 4.0, -1.2]
        d, b = rng.uniform(0.6, 4.0, n), rng.uniform(-0.8, 0.8, n)
        p[1:, 0] = 5.0 + d[1:] * np.cos(b[1:])
        p[1:, 1] = 4.0 + d[1:] * np.sin(b[1:])
        p[1:, 2] = -1.2 + rng.uniform(-0.5, 0.5, n - 1)
        yaw = rng.uniform(-math.pi, math.pi, n)
        pitch = rng.uniform(-0.1, 0.1, n)
        cams.render(p, quat_to_rotmat(euler_to_quat(np.zeros(n), pitch, yaw)))
        out.append(cams.frames[0].copy())
    return out


def drawn_frames(count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        img = blank(noise_sigma=3.0, seed=k)
        for _ in range(int(rng.integers(1, 4))):
            draw_blimp(img, rng.uniform(-0.6, 0.6), rng.uniform(-0.2, 0.2),
                       rng.uniform(0.8, 3.5), rng.uniform(0, 2 * math.pi),
                       hue_bgr(int(rng.choice([0, 60, 120, 30]))))
        out.append(img)
    return out


def clutter_frames(count: int, seed: int) -> list[np.ndarray]:
    """Random colour patches (every hue, saturations and values about the floors, cut by the
    border), lone pixels, and uniform or random backgrounds."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        if rng.random() < 0.3:
            img = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
        else:
            img = np.full((240, 320, 3), rng.integers(0, 256, 3), np.uint8)
        for _ in range(int(rng.integers(0, 40))):
            x, y = int(rng.integers(-5, 320)), int(rng.integers(-5, 240))
            w, h = int(rng.integers(1, 30)), int(rng.integers(1, 30))
            px = np.uint8([[[rng.integers(0, 180), rng.integers(60, 256), rng.integers(40, 256)]]])
            colour = tuple(int(c) for c in cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0])
            if rng.random() < 0.5:
                cv2.rectangle(img, (x, y), (x + w, y + h), colour, -1)
            else:
                cv2.ellipse(img, (x, y), (w, h), float(rng.uniform(0, 180)), 0, 360, colour, -1)
        for _ in range(int(rng.integers(0, 200))):
            img[rng.integers(0, 240), rng.integers(0, 320)] = rng.integers(0, 256, 3)
        out.append(img)
    return out


def jpeg(img: np.ndarray) -> np.ndarray:
    data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


TARGET_SETS = {
    # the simulator's table: one floor, disjoint hues (one lookup table for all targets)
    "band": targets_for(1, sitl_config(12).blimps),
    "tinted": targets_for(1, sitl_config(12, tinted=True).blimps),
    # floors that differ and hues that overlap: a mask per target, the lowest floors' region
    "mixed": [Target(2, Identity(hue_range=(54, 66), sat_min=100, val_min=50), 0.4),
              Target(3, Identity(hue_range=(174, 6), sat_min=140, val_min=90), 0.4),
              Target(4, Identity(hue_range=(60, 130), sat_min=120, val_min=80, tinted=True),
                     0.4)],
    # floors that admit grey: no cheap test, the whole frame is the region
    "grey": [Target(2, Identity(hue_range=(54, 66), sat_min=0, val_min=0), 0.4),
             Target(3, Identity(hue_range=(114, 126), sat_min=0, val_min=0), 0.4)],
}


def assert_same_detections(frames: list[np.ndarray], sets=("band", "tinted", "mixed")) -> int:
    seen = 0
    for name in sets:
        new, ref = BandDetector(TARGET_SETS[name]), vision_reference.BandDetector(
            TARGET_SETS[name])
        for k, frame in enumerate(frames):
            want = ref.detect(frame)
            assert new.detect(frame) == want, f"{name} targets, frame {k}"
            seen += len(want)
    return seen


@pytest.mark.skipif(not HAVE_SITL_CAMERA, reason="sitl.camera (the simulator's renderer) missing")
@pytest.mark.parametrize("livery,n", [("band", 3), ("tinted", 3), ("band", 12), ("tinted", 12)])
def test_same_detections_as_the_full_frame_detector_on_sim_frames(livery, n):
    frames = sim_frames(12, n, livery, seed=n)
    assert assert_same_detections(frames + [jpeg(f) for f in frames[::2]]) > 0


def test_same_detections_as_the_full_frame_detector_on_drawn_frames():
    frames = drawn_frames(15, seed=6)
    assert assert_same_detections(frames + [jpeg(f) for f in frames]) > 0


def test_same_detections_as_the_full_frame_detector_on_clutter():
    assert assert_same_detections(clutter_frames(25, seed=5),
                                  ("band", "tinted", "mixed", "grey")) > 0


def test_a_frame_without_colour_has_no_detection():
    frame = blank(noise_sigma=3.0)
    assert BandDetector(TARGET_SETS["band"]).detect(frame) == []


def test_a_small_blob_is_found_as_the_full_frame_detector_finds_it_at_every_parity():
    # 3 x 4 px (area 12, the least): its pixels on even rows and columns of the frame (the
    # presence histogram's) are 4 from an even column, 2 from an odd one: found, then not
    found = {}
    for x in (100, 101):
        for y in (50, 51):
            frame = blank(noise_sigma=0.0)
            frame[y:y + 4, x:x + 3] = hue_bgr(60)
            want = vision_reference.BandDetector(TARGET_SETS["band"]).detect(frame)
            assert BandDetector(TARGET_SETS["band"]).detect(frame) == want
            found[x, y] = len(want)
    assert found == {(100, 50): 1, (100, 51): 1, (101, 50): 0, (101, 51): 0}
