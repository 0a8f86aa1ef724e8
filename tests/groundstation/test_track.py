"""The Kalman filter per (observer, target) pair (issue 5, "Vision"): it estimates the range rate
that eq (6) needs (no velocity sensor), bridges short dropouts, gates outliers, restarts on a
target that really moved, and takes clipped detections as bearing only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.config import default_calibration
from groundstation.estimate import Track, TrackParams
from groundstation.vision import Detection

CAL = default_calibration()
FPS = 30.0


def detection(distance_m: float, bearing_rad: float = 0.0, y_m: float = 0.0,
              noise_px: float = 0.0, rng=None, clipped: bool = False,
              l0_m: float = 0.4) -> Detection:
    """What a perfect detector reports for a target at (distance, bearing) (eqs 2-3 inverted)."""
    z = distance_m * math.cos(bearing_rad)
    x = distance_m * math.sin(bearing_rad)
    e = rng.normal(0, noise_px, 3) if rng is not None else np.zeros(3)
    lf = CAL.focal_px * l0_m / z + e[0]
    i = CAL.principal_point_px[0] + CAL.focal_px * x / z + e[1]
    j = CAL.principal_point_px[1] + CAL.focal_px * y_m / z + e[2]
    return Detection(2, (i, j), lf, l0_m, lf * lf / 3, clipped, "band", (0, 0, 1, 1))


def fly(track: Track, t0: float, seconds: float, distance, bearing=lambda t: 0.0,
        noise_px=0.5, seed=0, yaw_rate=0.0):
    rng = np.random.default_rng(seed)
    t = t0
    for k in range(int(seconds * FPS)):
        t = t0 + k / FPS
        track.update(t, detection(distance(t), bearing(t), noise_px=noise_px, rng=rng),
                     yaw_rate)
    return t


def test_range_rate_of_a_receding_target():
    # the leader drifts away at 0.2 m/s from 1.5 m
    track = Track(2, CAL)
    t = fly(track, 0.0, 4.0, lambda t: 1.5 + 0.2 * t)
    est = track.estimate(t)
    assert est.distance_m == pytest.approx(1.5 + 0.2 * t, abs=0.03)
    assert est.range_rate_m_s == pytest.approx(0.2, abs=0.04)
    assert est.valid and est.seen


def test_short_dropout_is_bridged_by_prediction():
    track = Track(2, CAL, TrackParams(bridge_s=1.0))
    t = fly(track, 0.0, 3.0, lambda t: 1.5 + 0.1 * t)
    # 0.8 s without a detection (occlusion): still valid, extrapolated at the range rate
    track.update(t + 0.8, None)
    est = track.estimate(t + 0.8)
    assert est.valid and not est.seen
    assert est.distance_m == pytest.approx(1.5 + 0.1 * (t + 0.8), abs=0.04)


def test_long_dropout_invalidates_the_track():
    track = Track(2, CAL, TrackParams(bridge_s=1.0))
    t = fly(track, 0.0, 2.0, lambda t: 1.5)
    track.update(t + 1.2, None)
    assert not track.estimate(t + 1.2).valid
    # and the next detection restarts it at once, wherever the target is now
    track.update(t + 1.25, detection(2.4))
    est = track.estimate(t + 1.25)
    assert est.valid and est.distance_m == pytest.approx(2.4, abs=0.01)


OUTLIERS = [
    # (what, the bad detection)
    ("half_length", detection(3.0)),                 # a band half hidden: twice the range
    ("wrong_side", detection(1.5, bearing_rad=0.5)),  # a blob of the same hue elsewhere
    ("too_near", detection(0.7)),
]


@pytest.mark.parametrize("what,bad", OUTLIERS, ids=[c[0] for c in OUTLIERS])
def test_single_outlier_is_rejected(what, bad):
    track = Track(2, CAL)
    t = fly(track, 0.0, 2.0, lambda t: 1.5)
    accepted = track.accepted
    assert not track.update(t + 1 / FPS, bad)
    assert track.accepted == accepted and track.rejected == 1
    est = track.estimate(t + 1 / FPS)
    assert est.distance_m == pytest.approx(1.5, abs=0.03)
    assert est.bearing_rad == pytest.approx(0.0, abs=0.01)


def test_target_that_really_jumped_is_taken_after_a_few_frames():
    params = TrackParams(reinit_after=5)
    track = Track(2, CAL, params)
    t = fly(track, 0.0, 2.0, lambda t: 1.5)
    results = [track.update(t + k / FPS, detection(2.6)) for k in range(1, 8)]
    assert results[:5] == [False] * 5 and results[5]
    assert track.estimate(t + 6 / FPS).distance_m == pytest.approx(2.6, abs=0.02)


def test_clipped_detection_updates_bearing_only():
    track = Track(2, CAL)
    t = fly(track, 0.0, 2.0, lambda t: 1.5, bearing=lambda t: 0.55)
    before = track.estimate(t)
    # at the image edge: the band is cut (its l_f says 3 m) but its bearing is still true
    clipped = detection(3.0, bearing_rad=0.57, clipped=True)
    assert track.update(t + 1 / FPS, clipped)
    after = track.estimate(t + 1 / FPS)
    assert after.distance_m == pytest.approx(before.distance_m, abs=0.01)
    assert after.bearing_rad > before.bearing_rad


def test_own_yaw_rate_moves_the_predicted_bearing():
    # the follower turns right at 0.3 rad/s while the target is hidden: the target moves left
    track = Track(2, CAL)
    t = fly(track, 0.0, 2.0, lambda t: 1.5, noise_px=0.0)
    track.update(t + 0.5, None, yaw_rate_rad_s=0.3)
    assert track.estimate(t + 0.5).bearing_rad == pytest.approx(-0.15, abs=0.01)


def test_a_target_approaching_at_the_frame_edge_is_ranged_by_its_cut_outline():
    """A target seen only cut by the frame's edge gives its bearing, and its outline in view an
    upper bound of its range (estimate.clipped_range_max): a track farther than the bound is
    brought to it, so a target that closes in at the edge is not ranged where it was (the LR
    course: a follower's track held 1.56 m while its leader closed to 0.4 m)."""
    def approach(params: TrackParams) -> tuple[float, float]:
        track = Track(2, CAL, params)
        t = fly(track, 0.0, 2.0, lambda t: 1.5, bearing=lambda t: 0.5)
        rng = np.random.default_rng(1)
        d = 1.5
        for k in range(int(2.0 * FPS)):              # 0.45 m/s closer, cut by the edge
            d = 1.5 - 0.45 * (k + 1) / FPS
            assert track.update(t + (k + 1) / FPS, detection(d, 0.5, noise_px=0.5, rng=rng,
                                                             clipped=True))
        return track.estimate(t + 2.0).distance_m, d

    bounded, true_d = approach(TrackParams(clipped_range_bound=True))
    frozen, _ = approach(TrackParams(clipped_range_bound=False))
    assert true_d == pytest.approx(0.6)
    assert frozen > 1.4                        # bearing only: the range stays where it was
    assert true_d <= bounded < true_d / 0.93 + 0.25   # never nearer than the truth


@pytest.mark.parametrize("livery", ["tinted", "band"])
def test_a_cut_outline_never_bounds_the_range_below_the_truth(livery):
    """clipped_range_max on the simulator's frames of a target cut by the frame's edge (0.45-1.65
    m, bearings 0.45-0.76 rad either side, 0.05 and 0.3 m below the camera, every 45 deg of its
    yaw, as rendered and through JPEG): the bound is at or beyond the true horizontal distance
    in every frame, and for the tinted envelope within 1.5 times it in most."""
    import cv2

    from groundstation.config import sitl_config
    from groundstation.estimate import clipped_range_max
    from groundstation.vision import BlimpDetector, targets_for
    from sitl.camera import Cameras
    from sitl.frames import euler_to_quat, quat_to_rotmat
    from sitl.params import CameraParams

    params = CameraParams()
    cams = Cameras(params, 2, np.random.default_rng(3), [1, 2], livery)
    cfg = sitl_config(2, tinted=livery == "tinted")
    cal = cfg.blimp(1).calibration
    det = BlimpDetector(targets_for(1, cfg.blimps))
    observer = np.array([5.0, 4.0, -1.2])
    camera = observer + np.array(params.position_m)
    ratios = []
    for d in (0.45, 0.75, 1.05, 1.35, 1.65):
        for b in (-0.76, -0.6, -0.45, 0.45, 0.6, 0.76):
            for dz in (0.05, 0.3):
                for k in range(8):
                    target = camera + [d * math.cos(b), d * math.sin(b), dz]
                    cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
                        np.zeros(2), np.zeros(2), np.array([0.0, b + math.radians(45 * k)]))))
                    frame = cams.frames[0].copy()
                    jpeg = cv2.imdecode(cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY,
                                                                     85])[1], cv2.IMREAD_COLOR)
                    for img in (frame, jpeg):
                        for x in det.detect(img):
                            if x.sysid == 2 and x.clipped:
                                ratios.append(clipped_range_max(x, cal, b) / d)
    ratios = np.array(ratios)
    assert len(ratios) > 300
    assert ratios.min() >= 1.0, ratios.min()
    if livery == "tinted":
        assert np.mean(ratios <= 1.5) > 0.5
