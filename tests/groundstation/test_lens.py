"""Lens calibration (issue 20): the simulator's wide lens (sitl/params.py "wide120": 640 x 480,
f = 234 px, barrel distortion k1 = -0.12, k2 = 0.015, OpenCV's model), its chessboard frames
(sitl/chessboard.py), `blimp-gs calibrate --chessboard` (groundstation/lens.py: OpenCV's
findChessboardCorners and calibrateCamera) and the undistortion of detections before eqs 1-3.
The lens is only ever known to the ground station through the chessboard."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundstation.config import Calibration, ConfigError, parse_swarm, sitl_config
from groundstation.estimate import relative_position
from groundstation.lens import (
    calibrate_chessboard,
    find_corners,
    undistort_detection,
    undistort_points,
    write_calibration,
)
from groundstation.vision import BlimpDetector, Detection, targets_for
from sitl.camera import Cameras, camera_matrix
from sitl.chessboard import board_points, chessboard_frames, chessboard_views
from sitl.frames import euler_to_quat, quat_to_rotmat
from sitl.params import lens_preset

REPO = Path(__file__).resolve().parents[2]
WIDE = lens_preset("wide120")
PATTERN, SQUARE_M = (9, 6), 0.04


@pytest.fixture(scope="module")
def fitted() -> Calibration:
    return calibrate_chessboard(chessboard_frames(WIDE, 40, np.random.default_rng(1)), PATTERN,
                                SQUARE_M).calibration


def test_the_simulated_lens_puts_the_chessboard_where_opencvs_model_does():
    """The corners found in the rendered frames sit where cv2.projectPoints puts the board's
    corners through the preset's intrinsics and distortion (0.15 px RMS measured)."""
    k, dist = camera_matrix(WIDE), np.array(WIDE.distortion)
    errors = []
    for frame, r, t in chessboard_views(WIDE, 8, np.random.default_rng(2), PATTERN, SQUARE_M):
        found = find_corners(frame, PATTERN)
        if found is None:
            continue
        want = cv2.projectPoints((r @ board_points(PATTERN, SQUARE_M).T).T + t, np.zeros(3),
                                 np.zeros(3), k, dist)[0].reshape(-1, 2) - 0.5  # centres at 0
        errors += list(np.linalg.norm(found.reshape(-1, 2) - want, axis=1))
    assert len(errors) >= 5 * 54
    assert math.sqrt(np.mean(np.square(errors))) < 0.3 and max(errors) < 0.6


def test_the_chessboard_gives_back_the_lens(fitted):
    """Measured: f 234.1 px (234.0), principal point (320.1, 239.6) ((320, 240)), k1 -0.1205
    (-0.12), k2 0.0153 (0.015), reprojection RMS 0.16 px."""
    assert fitted.focal_px == pytest.approx(WIDE.focal_px, rel=0.005)
    assert fitted.principal_point_px == pytest.approx((320.0, 240.0), abs=1.5)
    assert fitted.image_size_px == (640, 480)
    k1, k2, p1, p2, _ = fitted.distortion
    assert k1 == pytest.approx(-0.12, abs=0.005) and k2 == pytest.approx(0.015, abs=0.005)
    assert abs(p1) < 1e-3 and abs(p2) < 1e-3


def test_too_few_boards_is_a_clear_error():
    blank = [np.full((480, 640, 3), 128, np.uint8)] * 10
    with pytest.raises(ValueError, match="found whole in 0 of 10 frames; at least 8"):
        calibrate_chessboard(blank, PATTERN, SQUARE_M)


def ranges(cal: Calibration) -> np.ndarray:
    """Relative range errors of the wide lens's detections of a blimp at 1-3 m, bearings
    -0.8..0.8 rad (the lens's edges), three yaws, through JPEG, ranged with cal."""
    cams = Cameras(WIDE, 2, np.random.default_rng(3), [1, 2], "tinted")
    det = BlimpDetector(targets_for(1, sitl_config(2, tinted=True).blimps))
    observer = np.array([5.0, 4.0, -1.2])
    camera = observer + np.array(WIDE.position_m)
    out = []
    for d in (1.0, 1.5, 2.0, 2.5, 3.0):
        for b in (-0.8, -0.4, 0.0, 0.4, 0.8):
            for yaw in (0.0, 1.0, 2.1):
                target = camera + d * np.array([math.cos(b), math.sin(b), 0.0])
                cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
                    np.zeros(2), np.zeros(2), np.array([0.0, b + yaw]))))
                jpeg = cv2.imdecode(cv2.imencode(".jpg", cams.frames[0])[1], cv2.IMREAD_COLOR)
                found = [x for x in det.detect(jpeg) if x.sysid == 2 and not x.clipped]
                if found:
                    x = undistort_detection(found[0], cal) if cal.distorted else found[0]
                    out.append((relative_position(x, cal).distance_m - d) / d)
    assert len(out) >= 60
    return np.abs(out)


def test_a_calibrated_wide_lens_ranges_within_5_percent(fitted):
    """With the chessboard's calibration the range error stays within 5 % over 1-3 m, to the
    lens's edges; with the nominal pinhole of a 120 deg camera (f = 320 / tan 60 deg) it is
    off by a fifth, and the true focal length without the distortion is not enough either.
    Measured over a finer grid (bench/bench_lens.py): worst 2.9 % / RMS 0.9 % (calibrated),
    22.1 % / 14.4 % (nominal pinhole), 8.4 % / 3.8 % (f alone)."""
    calibrated = ranges(fitted)
    assert calibrated.max() <= 0.05, calibrated.max()
    nominal = ranges(Calibration(320.0 / math.tan(math.radians(60.0)), (320.0, 240.0),
                                 (640, 480)))
    assert nominal.max() > 0.15
    focal_only = ranges(replace(fitted, distortion=()))
    assert focal_only.max() > calibrated.max() + 0.02


def test_undistortion_is_the_identity_without_distortion_and_pulls_the_edges_out():
    pinhole = Calibration(234.0, (320.0, 240.0), (640, 480), (0.0, 0.0, 0.0, 0.0, 0.0))
    pts = np.array([[10.0, 10.0], [320.0, 240.0], [600.0, 300.0]])
    assert np.allclose(undistort_points(pts, pinhole), pts, atol=1e-9)
    barrel = replace(pinhole, distortion=WIDE.distortion)
    moved = undistort_points(pts, barrel)
    assert np.allclose(moved[1], (320.0, 240.0), atol=1e-9)        # the principal point
    r_in, r_out = (np.linalg.norm(p - (320.0, 240.0), axis=1) for p in (pts, moved))
    assert (r_out[[0, 2]] > r_in[[0, 2]] + 5).all()                # barrel: pulled out
    det = Detection(2, (560.0, 240.0), 40.0, 0.4, 1600.0, False, "silhouette",
                    (530, 220, 60, 40), 0.8)
    und = undistort_detection(det, barrel)
    assert und.centre_px[0] > 580 and und.length_px > 40.0 and und.bbox_px[2] > 60


def test_the_pipeline_ranges_through_the_calibrated_lens(fitted):
    """A swarm file's distortion makes the pipeline undistort every detection before eqs
    1-3: blimp 1's camera (the wide lens) tracks blimp 2 at 2.0 m, 0.7 rad right, within 5 %."""
    from groundstation.app import Pipeline

    cfg = sitl_config(2, tinted=True)
    cfg = replace(cfg, blimps=(replace(cfg.blimps[0], calibration=fitted), cfg.blimps[1]))
    pipe = Pipeline(cfg)
    cams = Cameras(WIDE, 2, np.random.default_rng(4), [1, 2], "tinted")
    observer = np.array([5.0, 4.0, -1.2])
    target = observer + np.array(WIDE.position_m) + 2.0 * np.array([math.cos(0.7),
                                                                    math.sin(0.7), 0.0])
    raw = BlimpDetector(targets_for(1, cfg.blimps))
    for k in range(5):
        cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
            np.zeros(2), np.zeros(2), np.array([0.0, 2.3]))))
        dets = pipe.on_frame(1, 0.1 * k, cams.frames[0].copy())
    (mine,) = [d for d in dets if d.sysid == 2]
    (theirs,) = [d for d in raw.detect(cams.frames[0]) if d.sysid == 2]
    assert mine.centre_px[0] > theirs.centre_px[0] + 5            # moved out: undistorted
    est = pipe.estimate(1, 2, 0.4)
    assert est.distance_m == pytest.approx(2.0, rel=0.05)
    assert est.bearing_rad == pytest.approx(0.7, abs=math.radians(3))


SWARM = """[[blimp]]
sysid = 1
mavlink = "udpout:127.0.0.1:14561"
camera = "0"
[blimp.identity]
hue_range = [174, 6]
[blimp.calibration]
d0_m = 1.5
l0_f_px = 60.9

[[blimp]]
sysid = 2
mavlink = "udpout:127.0.0.1:14562"
camera = "1"
[blimp.identity]
hue_range = [50, 70]
"""


def test_the_calibration_is_written_into_the_swarm_file(tmp_path, fitted):
    path = tmp_path / "swarm.toml"
    path.write_text(SWARM)
    write_calibration(path, 2, fitted)                  # a table added to blimp 2's block
    cfg = parse_swarm(path.read_text())
    assert cfg.blimp(2).calibration.distortion == pytest.approx(fitted.distortion, abs=1e-6)
    assert cfg.blimp(2).calibration.focal_px == pytest.approx(fitted.focal_px, abs=1e-3)
    assert cfg.blimp(1).calibration == parse_swarm(SWARM).blimp(1).calibration
    assert (tmp_path / "swarm.toml.bak").read_text() == SWARM
    write_calibration(path, 1, replace(fitted, focal_px=200.0))   # blimp 1's table replaced
    cfg = parse_swarm(path.read_text())
    assert cfg.blimp(1).calibration.focal_px == pytest.approx(200.0)
    assert cfg.blimp(2).calibration.focal_px == pytest.approx(fitted.focal_px, abs=1e-3)
    assert "d0_m" not in path.read_text()
    with pytest.raises(ValueError, match="no blimp with sysid 7"):
        write_calibration(path, 7, fitted)
    inline = SWARM.replace('[blimp.calibration]\nd0_m = 1.5\nl0_f_px = 60.9\n', '') \
        .replace('camera = "0"', 'camera = "0"\ncalibration = { focal_px = 228.5 }')
    path.write_text(inline)
    with pytest.raises(ValueError, match="add these lines to blimp 1 by hand"):
        write_calibration(path, 1, fitted)
    assert path.read_text() == inline                   # nothing written


@pytest.mark.parametrize("value, message", [
    ("[0.1, 0.2]", "must be 4 or 5 numbers"),
    ("[20.0, 0, 0, 0]", r"within \+-10"),
    ('["a", 0, 0, 0]', "must be 4 or 5 numbers"),
])
def test_a_bad_distortion_names_the_line(value, message):
    text = SWARM.replace("l0_f_px = 60.9", f"l0_f_px = 60.9\ndistortion = {value}")
    with pytest.raises(ConfigError, match=message) as err:
        parse_swarm(text, "swarm.toml")
    assert "swarm.toml:10" in str(err.value)


def test_calibrate_from_the_command_line_on_a_simulated_chessboard(tmp_path):
    video = tmp_path / "board.avi"
    out = subprocess.run([sys.executable, "-m", "sitl", "chessboard", "--lens", "wide120",
                          "--frames", "30", "--out", str(video)], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    swarm = tmp_path / "swarm.toml"
    swarm.write_text(SWARM)
    cal = subprocess.run([sys.executable, "-m", "groundstation.cli", "calibrate", "--camera",
                          str(video), "--chessboard", "9x6", "--square", "0.04", "--frames",
                          "30", "--swarm", str(swarm), "--target", "1", "--write"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert cal.returncode == 0, cal.stderr
    assert "reprojection RMS" in cal.stdout and "written into blimp 1" in cal.stdout
    got = parse_swarm(swarm.read_text()).blimp(1).calibration
    assert got.focal_px == pytest.approx(WIDE.focal_px, rel=0.01)
    bad = subprocess.run([sys.executable, "-m", "groundstation.cli", "calibrate", "--camera",
                          str(video), "--chessboard", "nine"], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "COLSxROWS" in bad.stderr



class ClosedPipe:
    """A stdout whose reader has gone (`blimp-gs ... | head -1`): every write raises."""

    def __init__(self, fd: int):
        self.fd = fd

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        pass

    def fileno(self):
        return self.fd


def test_a_reader_that_goes_away_is_no_error(tmp_path, monkeypatch):
    """`blimp-gs calibrate ... | head -1`: once the pipe's reader has gone, the command ends
    with status 0 and no traceback (blimp-log does the same)."""
    from groundstation.cli import main as gs_main

    video = tmp_path / "board.avi"
    from sitl.chessboard import write_video
    write_video(chessboard_frames(WIDE, 12, np.random.default_rng(5)), str(video))
    sink = open(tmp_path / "sink", "w")  # noqa: SIM115 - the fd the pipe is redirected onto
    try:
        monkeypatch.setattr(sys, "stdout", ClosedPipe(sink.fileno()))
        assert gs_main(["calibrate", "--camera", str(video), "--chessboard", "9x6",
                        "--frames", "12"]) == 0
    finally:
        monkeypatch.undo()
        sink.close()


def test_a_calibration_file_for_the_simulators_cameras(tmp_path, fitted, capsys):
    """`blimp-gs calibrate --chessboard --out FILE` writes a [calibration] table;
    `blimp-gs fly --sitl N --calibration FILE` gives every simulated camera that calibration
    (for `blimp-sitl run --lens wide120`), session.json names it, and the replay uses it."""
    from groundstation.cli import main as gs_main
    from groundstation.config import load_calibration
    from groundstation.lens import calibration_toml
    from tools.blimp_log.replay import session_config

    path = tmp_path / "wide.toml"
    path.write_text(calibration_toml(fitted, "calibration"))
    got = load_calibration(path)
    assert got.focal_px == pytest.approx(fitted.focal_px, abs=1e-3)
    assert got.distortion == pytest.approx(fitted.distortion, abs=1e-6)
    assert got.image_size_px == (640, 480)
    logs = tmp_path / "logs"
    assert gs_main(["fly", "--sitl", "2", "--duration", "0.5", "--calibration", str(path),
                    "--log-dir", str(logs), "--no-video"]) == 0
    (folder,) = logs.iterdir()
    info = json.loads((folder / "session.json").read_text())
    assert info["calibration"] == str(path.resolve())
    assert all(b.calibration == got for b in session_config(info).blimps)
    bad = tmp_path / "bad.toml"
    bad.write_text("[calibration]\nfocal_px = -3\n")
    with pytest.raises(ConfigError, match="bad.toml:2: calibration.focal_px"):
        load_calibration(bad)
    bad.write_text("[blimp]\nx = 1\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_calibration(bad)
    capsys.readouterr()
    assert gs_main(["fly", "--sitl", "2", "--calibration", str(bad)]) == 2
    assert "bad.toml" in capsys.readouterr().err
