"""Wide lenses (issue 20, "Lens calibration"): paper eqs 1-3 assume a pinhole, and a cheap Wi-Fi
camera's lens bends straight lines. `calibrate_chessboard` fits OpenCV's camera model (focal
length, principal point, distortion k1, k2, p1, p2, k3) to frames of a printed chessboard
(cv2.findChessboardCorners, cv2.calibrateCamera); `undistort_detection` moves a detection's
points to where the pinhole of the same focal length would have seen them
(cv2.undistortPoints), so eqs 1-3 and the layout see a pinhole; `write_calibration` puts a
blimp's calibration into its swarm file. Pixel coordinates have their edges at integers (the
detector's and eqs 1-3's convention), OpenCV's have pixel centres at integers: 0.5 px apart.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from groundstation.config import Calibration, ConfigError, parse_swarm
from groundstation.vision import Detection

UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def camera_matrix(cal: Calibration) -> np.ndarray:
    """The intrinsics in OpenCV's convention (pixel centres at integers)."""
    cx, cy = cal.principal_point_px
    return np.array([[cal.focal_px, 0.0, cx - 0.5], [0.0, cal.focal_px, cy - 0.5],
                     [0.0, 0.0, 1.0]])


def undistort_points(pts_px: np.ndarray, cal: Calibration) -> np.ndarray:
    """(K, 2) image points (edges at integers) -> where the pinhole of cal's focal length and
    principal point puts the same rays (edges at integers)."""
    k = camera_matrix(cal)
    pts = np.asarray(pts_px, np.float64).reshape(-1, 1, 2) - 0.5
    out = cv2.undistortPointsIter(pts, k, np.array(cal.distortion, np.float64), None, k,
                                  UNDISTORT_CRITERIA)
    return out.reshape(-1, 2) + 0.5


def undistort_detection(det: Detection, cal: Calibration) -> Detection:
    """The detection as the pinhole would have made it: its centre, the ends of its vertical
    reference length l_f (through the centre) and the middle of its bounding box's sides are
    undistorted; l_f is the distance of the two ends, the box spans the undistorted sides."""
    ci, cj = det.centre_px
    half = det.length_px / 2.0
    x, y, w, h = det.bbox_px
    pts = undistort_points(np.array([[ci, cj], [ci, cj - half], [ci, cj + half],
                                     [x, cj], [x + w, cj], [ci, y], [ci, y + h]]), cal)
    centre, top, bottom, left, right, upper, lower = pts
    length = float(np.hypot(*(bottom - top)))
    bbox = (int(math.floor(left[0])), int(math.floor(upper[1])),
            int(round(right[0] - left[0])), int(round(lower[1] - upper[1])))
    scale = length / det.length_px if det.length_px > 0 else 1.0
    return replace(det, centre_px=(float(centre[0]), float(centre[1])), length_px=length,
                   area_px=det.area_px * scale * scale, bbox_px=bbox)


@dataclass(frozen=True)
class LensCalibration:
    calibration: Calibration
    rms_px: float              # reprojection error of the fit
    frames_used: int
    frames_seen: int


def find_corners(frame: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """The chessboard's inner corners (OpenCV's convention), refined to sub-pixel; None when
    the whole board is not found."""
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    ok, corners = cv2.findChessboardCorners(
        grey, pattern, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    # the refinement window about a quarter of the smallest square: a window wider than the
    # square reaches the next corner (measured on 8 px squares: 1.5 px RMS with 5 px, 0.27
    # with 3 px)
    pts = corners.reshape(pattern[1], pattern[0], 2)
    step = min(np.linalg.norm(np.diff(pts, axis=0), axis=2).min(),
               np.linalg.norm(np.diff(pts, axis=1), axis=2).min())
    half = int(min(max(round(step / 4.0), 2), 11))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    return cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), crit)


def calibrate_chessboard(frames: Iterable[np.ndarray], pattern: tuple[int, int],
                         square_m: float, min_frames: int = 8) -> LensCalibration:
    """Fit one focal length (square pixels), the principal point and k1, k2, p1, p2, k3 to
    the frames where the whole board is found. A ValueError says what is missing."""
    cols, rows = pattern
    board = np.zeros((rows * cols, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    object_pts, image_pts, size, seen = [], [], None, 0
    for frame in frames:
        seen += 1
        size = (frame.shape[1], frame.shape[0])
        corners = find_corners(frame, pattern)
        if corners is not None:
            object_pts.append(board)
            image_pts.append(corners)
    if len(image_pts) < min_frames:
        raise ValueError(f"the {cols}x{rows} chessboard was found whole in {len(image_pts)} of "
                         f"{seen} frames; at least {min_frames} are needed (show the whole "
                         f"board, tilted, in every part of the image)")
    w, h = size
    f0 = w / 2.0 / math.tan(math.radians(60.0))
    k0 = np.array([[f0, 0.0, w / 2.0 - 0.5], [0.0, f0, h / 2.0 - 0.5], [0.0, 0.0, 1.0]])
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO
    rms, k, dist, _, _ = cv2.calibrateCamera(object_pts, image_pts, size, k0, np.zeros(5),
                                             flags=flags)
    cal = Calibration(float(k[0, 0]), (float(k[0, 2]) + 0.5, float(k[1, 2]) + 0.5), (w, h),
                      tuple(float(c) for c in dist.ravel()[:5]))
    return LensCalibration(cal, float(rms), len(image_pts), seen)


def calibration_toml(cal: Calibration, table: str = "blimp.calibration") -> str:
    """The swarm file's [blimp.calibration] table for cal (or another table name: a
    calibration file's [calibration], config.load_calibration)."""
    return (f"[{table}]\n"
            f"focal_px = {cal.focal_px:.3f}\n"
            f"principal_point_px = [{cal.principal_point_px[0]:.3f}, "
            f"{cal.principal_point_px[1]:.3f}]\n"
            f"image_size_px = [{cal.image_size_px[0]}, {cal.image_size_px[1]}]\n"
            f"distortion = [{', '.join(f'{c:.6g}' for c in cal.distortion)}]\n")


_HEADER = re.compile(r"^\s*\[")


def write_calibration(path: str | Path, sysid: int, cal: Calibration) -> str:
    """Put cal into blimp sysid's `[blimp.calibration]` table of the swarm file at path (the
    table replaced, or added at the end of that blimp's `[[blimp]]` block); the old file is kept
    as path + ".bak". The edited file must parse and give that blimp this calibration, else
    nothing is written and a ValueError says why (e.g. a calibration written as an inline
    table: edit it by hand, with calibration_toml's lines). Returns the new text."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    cfg = parse_swarm(text, str(path))               # a broken file stays as it is
    index = [b.sysid for b in cfg.blimps].index(sysid) if sysid in cfg.order else None
    if index is None:
        raise ValueError(f"{path}: no blimp with sysid {sysid} (it has {list(cfg.order)})")
    lines = text.splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if line.strip().startswith("[[blimp]]")]
    start = starts[index]
    end = next((i for i in range(start + 1, len(lines)) if _HEADER.match(lines[i])
                and not lines[i].strip().startswith("[blimp.")), len(lines))
    end = next((i for i in starts if i > start), end)
    block = lines[start:end]
    cal_at = next((i for i, line in enumerate(block)
                   if line.strip().startswith("[blimp.calibration]")), None)
    new_table = calibration_toml(cal).splitlines(keepends=True)
    if cal_at is None:
        if block and not block[-1].endswith("\n"):
            block[-1] += "\n"
        block = block + ["\n"] + new_table
    else:
        stop = next((i for i in range(cal_at + 1, len(block)) if _HEADER.match(block[i])),
                    len(block))
        block = block[:cal_at] + new_table + (["\n"] if stop < len(block) else []) + block[stop:]
    new_text = "".join(lines[:start] + block + lines[end:])
    try:
        got = parse_swarm(new_text, str(path)).blimp(sysid).calibration
    except ConfigError as exc:
        raise ValueError(f"{path}: the calibration could not be written in ({exc}); add these "
                         f"lines to blimp {sysid} by hand:\n{calibration_toml(cal)}") from exc
    if not (abs(got.focal_px - cal.focal_px) < 1e-2 and len(got.distortion) == 5):
        raise ValueError(f"{path}: blimp {sysid}'s calibration is written in a form this tool "
                         f"does not edit; add these lines to it by hand:\n{calibration_toml(cal)}")
    path.with_name(path.name + ".bak").write_text(text, encoding="utf-8")
    path.write_text(new_text, encoding="utf-8")
    return new_text
