"""Simulated chessboard frames through a camera's lens (issue 20, lens calibration): what a lab
records by holding a printed board in front of a blimp's camera, for `blimp-gs calibrate
--chessboard`. A flat board (pattern = inner corners, cols x rows, square_m squares, one white
square of margin) at 0.3-0.9 m, tilted up to 35 deg, its centre on a ray through a random pixel
of the image (so that the set covers the whole image, its corners too), wholly inside the
image; drawn on the pinhole canvas (sitl/camera.py lens_maps) by its homography, then through
the lens, then the camera's image noise. `blimp-sitl chessboard --lens wide120 --out FILE`
writes the frames as an MJPEG AVI (30 fps) that `blimp-gs calibrate --camera FILE` reads.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sitl.camera import camera_matrix, lens_maps, undistort_normalized
from sitl.params import CameraParams

TEXTURE_PX = 24                 # texture pixels per square
BACKGROUND = (140, 140, 140)


def _texture(pattern: tuple[int, int]) -> np.ndarray:
    cols, rows = pattern
    nx, ny = cols + 1 + 2, rows + 1 + 2          # squares plus a white square on each side
    img = np.full((ny * TEXTURE_PX, nx * TEXTURE_PX, 3), 235, np.uint8)
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                y, x = (j + 1) * TEXTURE_PX, (i + 1) * TEXTURE_PX
                img[y:y + TEXTURE_PX, x:x + TEXTURE_PX] = 25
    return img


def _rotation(yaw: float, pitch: float) -> np.ndarray:
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    return ry @ rx


def chessboard_frames(params: CameraParams, count: int, rng: np.random.Generator,
                      pattern: tuple[int, int] = (9, 6), square_m: float = 0.04) -> list:
    """`count` BGR frames of the board as `params`'s camera sees it (see the module)."""
    return [frame for frame, _, _ in chessboard_views(params, count, rng, pattern, square_m)]


def board_points(pattern: tuple[int, int], square_m: float) -> np.ndarray:
    """The inner corners in the board's plane (OpenCV's order: along a row first) [m]."""
    cols, rows = pattern
    pts = np.zeros((rows * cols, 3))
    pts[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return pts


def chessboard_views(params: CameraParams, count: int, rng: np.random.Generator,
                     pattern: tuple[int, int] = (9, 6), square_m: float = 0.04) -> list:
    """[(frame, R, t)]: each frame with the board's pose in the camera (x right, y down, z
    forward): a board point P is at R P + t."""
    cols, rows = pattern
    tex = _texture(pattern)
    if params.distorted:
        maps, canvas = lens_maps(params)
    else:
        maps, canvas = None, params
    kc = camera_matrix(canvas)
    kc[0, 2] -= 0.5                                  # drawing coordinates: centres at integers
    kc[1, 2] -= 0.5
    k_lens, dist = camera_matrix(params), np.array(params.distortion or (0.0,) * 5, np.float64)
    # texture pixel (centres at integers) -> board plane (metres, origin at the first inner
    # corner: the edge between texture pixels 2 TEXTURE_PX - 1 and 2 TEXTURE_PX)
    s = square_m / TEXTURE_PX
    off = s * 0.5 - 2 * square_m
    t_tex = np.array([[s, 0.0, off], [0.0, s, off], [0.0, 0.0, 1.0]])
    corners = np.array([[x, y, 0.0] for x in (-square_m, cols * square_m)
                        for y in (-square_m, rows * square_m)])
    centre = np.array([(cols - 1) * square_m / 2, (rows - 1) * square_m / 2, 0.0])
    w, h = params.width_px, params.height_px
    out = []
    while len(out) < count:
        ray = undistort_normalized(np.array([[rng.uniform(0, w), rng.uniform(0, h)]]), params)[0]
        d = rng.uniform(0.3, 0.9)
        direction = np.array([ray[0], ray[1], 1.0]) / math.hypot(math.hypot(*ray), 1.0)
        r = _rotation(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6))
        t = d * direction - r @ centre
        # wholly inside the lens's image (the corners, through the lens), not too small
        pts = (r @ corners.T).T + t
        if (pts[:, 2] < 0.1).any():
            continue
        img_pts = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k_lens, dist)[0].reshape(-1, 2)
        if not ((img_pts > 2).all() and (img_pts[:, 0] < w - 2).all()
                and (img_pts[:, 1] < h - 2).all()):
            continue
        if np.ptp(img_pts[:, 0]) < 6 * (cols + 1):
            continue
        hom = kc @ np.column_stack([r[:, 0], r[:, 1], t]) @ t_tex
        pinhole = cv2.warpPerspective(tex, hom, (canvas.width_px, canvas.height_px),
                                      flags=cv2.INTER_AREA, borderMode=cv2.BORDER_CONSTANT,
                                      borderValue=BACKGROUND)
        frame = cv2.remap(pinhole, *maps, cv2.INTER_LINEAR) if maps is not None else pinhole
        noise = rng.normal(0.0, params.noise_sigma, frame.shape)
        out.append((np.clip(frame + noise, 0, 255).astype(np.uint8), r, t))
    return out


def write_video(frames: list, path: str, fps: float = 30.0) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    if not writer.isOpened():
        raise OSError(f"cannot write the video {path}")
    for frame in frames:
        writer.write(frame)
    writer.release()
