"""Per-blimp nose cameras: pinhole (default 320x240, 70 deg horizontal FOV) looking along body x,
rendering the room (floor below the horizon, walls above) and the other blimps as in
blimpspec/identity.py: each envelope is the exact perspective outline of its ellipsoid (the conic of
the tangent cone), the colour band is its front-facing surface quads, drawn far to near (painter's
order) so nearer blimps occlude farther ones; then additive Gaussian image noise. The geometry of
every (observer, target) pair is computed in one batch; only cv2 drawing calls are per pair.
Pixel coordinates: pixel edges at integers, principal point (W/2, H/2), as paper eqs (1)-(3) use.
Fault injection: a camera can be stopped (no new frames) or frozen (its last image, byte for
byte, again and again); a faulted camera is not rendered, so the others' noise stays the same.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from blimpspec import identity as ident
from sitl.params import CameraParams

_SHIFT = 4                      # cv2 sub-pixel bits for drawing
_SCALE = float(1 << _SHIFT)
_BAND_SEGMENTS = 48
# a distorting lens's pinhole canvas has this many pixels per output pixel: the remap samples
# it point-wise, as the pinhole renderer draws, without the 1-px blur of sampling a canvas of
# the output's own scale (that blur read as a 1.3 % shorter range, measured)
LENS_SUPERSAMPLE = 2
NOISE_MAX = 15                  # image noise is clipped to +-15 levels
FAULTS = ("stop", "freeze")     # stop: no new frames; freeze: the last image again and again
# camera = PERM @ body: camera x right = body y, y down = body z, z forward = body x.
PERM = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _safe(bgr) -> tuple[int, int, int]:
    return tuple(int(min(max(c, NOISE_MAX + 1), 255 - NOISE_MAX - 1)) for c in bgr)


class Cameras:
    """The cameras of N blimps (one image buffer each, BGR uint8). A lens with distortion
    (CameraParams.distortion) renders the pinhole image on a canvas large enough for every ray
    the lens takes in, then maps it through OpenCV's distortion model (lens_maps, cv2.remap)
    before the noise: the same model cv2.calibrateCamera fits and cv2.undistortPoints inverts."""

    def __init__(self, params: CameraParams, n: int, rng: np.random.Generator,
                 sysids: list[int] | None = None, livery: str = "band"):
        if livery not in ("band", "tinted"):
            raise ValueError(f"livery must be 'band' or 'tinted', got {livery!r}")
        self.canvas: Cameras | None = None
        if params.distorted:
            self.maps, canvas = lens_maps(params)
            self.canvas = Cameras(canvas, n, np.random.default_rng(0), sysids, livery)
        self.params = params
        self.n = n
        self.livery = livery
        self.rng = rng
        self.sysids = sysids or list(range(1, n + 1))
        w, h = params.width_px, params.height_px
        self.focal_px = params.focal_px
        self.cx, self.cy = w / 2.0, h / 2.0
        # Drawing coordinates have pixel centres at integers: u_draw = u - 0.5.
        k_draw = np.array([[self.focal_px, 0.0, self.cx - 0.5],
                           [0.0, self.focal_px, self.cy - 0.5], [0.0, 0.0, 1.0]])
        self.k_draw = k_draw
        self.k_draw_inv = np.linalg.inv(k_draw)
        self.frames = np.zeros((n, h, w, 3), np.uint8)
        self._wall_img = np.empty((h, w, 3), np.uint8)
        self._wall_img[:] = _safe(params.wall_bgr)
        self._floor_img = np.empty((h, w, 3), np.uint8)
        self._floor_img[:] = _safe(params.floor_bgr)
        self._floor_bgr = _safe(params.floor_bgr)
        self.frame_index = 0
        self.period_us = int(round(1e6 / params.fps))
        self.faults: dict[int, str] = {}        # camera index -> "stop" | "freeze"
        a, b, _ = (ident.ENVELOPE_LENGTH_M / 2, ident.ENVELOPE_DIAMETER_M / 2,
                   ident.ENVELOPE_DIAMETER_M / 2)
        self.semi = np.array([a, b, b])
        half = ident.BAND_WIDTH_M / 2
        r_edge = b * np.sqrt(1.0 - (half / a) ** 2)
        phi = np.linspace(0.0, 2 * np.pi, _BAND_SEGMENTS, endpoint=False)
        ring = np.stack([np.cos(phi), np.sin(phi)])
        # Band corner points (3, 2S): ring at x = -half, then x = +half (body frame).
        self.band_pts = np.concatenate([
            np.vstack([np.full(_BAND_SEGMENTS, -half), r_edge * ring]),
            np.vstack([np.full(_BAND_SEGMENTS, half), r_edge * ring])], axis=1)
        mid = phi + np.pi / _BAND_SEGMENTS
        self.band_mid = np.vstack([np.zeros(_BAND_SEGMENTS), b * np.cos(mid), b * np.sin(mid)])
        self.band_nrm = np.vstack([np.zeros(_BAND_SEGMENTS), np.cos(mid), np.sin(mid)])
        s = np.arange(_BAND_SEGMENTS)
        s1 = (s + 1) % _BAND_SEGMENTS
        self.quad_idx = np.stack([s, s1, s1 + _BAND_SEGMENTS, s + _BAND_SEGMENTS], axis=1)
        self.colors = {k: _safe(ident.IDENTITIES[k].bgr if k in ident.IDENTITIES
                                else (40, 40, 40)) for k in self.sysids}
        self._envelope_bgr = _safe(ident.ENVELOPE_BGR)
        # Noise bank drawn once from the seeded generator: Gaussian, clipped to +-NOISE_MAX and
        # stored modulo 256, so one wrapping uint8 add applies it (every drawn colour keeps its
        # channels in [NOISE_MAX, 255 - NOISE_MAX], so nothing wraps). Each frame adds a randomly
        # chosen, randomly shifted tile.
        self._noise_pad = 16
        bank = 4
        raw = rng.normal(0.0, params.noise_sigma, (bank, h + self._noise_pad, w + self._noise_pad,
                                                   3))
        raw = np.clip(np.rint(raw), -NOISE_MAX, NOISE_MAX).astype(np.int16)
        self._noise = np.ascontiguousarray((raw % 256).astype(np.uint8))
        self._markers = {}
        if params.aruco:
            dic = cv2.aruco.getPredefinedDictionary(ident.ARUCO_DICT)
            for k in self.sysids:
                if k < 50:
                    img = cv2.aruco.generateImageMarker(dic, k, 60, borderBits=1)
                    img = cv2.copyMakeBorder(img, 10, 10, 10, 10, cv2.BORDER_CONSTANT,
                                             value=255)
                    # Black and white kept inside the noise-safe range (see _safe).
                    lo, hi = NOISE_MAX + 15, 255 - NOISE_MAX - 15
                    self._markers[k] = (lo + img.astype(np.float32) * ((hi - lo) / 255.0)
                                        ).astype(np.uint8)

    # ---- faults ----

    def set_fault(self, index: int, mode: str | None) -> None:
        """Camera `index` (0..N-1) stops ("stop"), freezes on its last image ("freeze") or works
        again (None). A faulted camera's buffer is left as it is."""
        if not 0 <= index < self.n:
            raise ValueError(f"camera index must be in 0..{self.n - 1}, got {index}")
        if mode is None:
            self.faults.pop(index, None)
        elif mode in FAULTS:
            self.faults[index] = mode
        else:
            raise ValueError(f"unknown camera fault {mode!r}; known: {', '.join(FAULTS)} or None")

    # ---- geometry ----

    def camera_poses(self, p: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) camera centres [m] world, (N,3,3) world-to-camera rotations."""
        centres = p + np.einsum("nij,j->ni", rot, np.asarray(self.params.position_m, float))
        w2c = PERM @ np.transpose(rot, (0, 2, 1))
        return centres, w2c

    def pair_geometry(self, p: np.ndarray, rot: np.ndarray):
        """Batch geometry of every (observer, target) pair with the target fully in front."""
        return self._pair_geometry(p, rot, *self.camera_poses(p, rot))

    def _pair_geometry(self, p, rot, centres, w2c):
        n = self.n
        obs, tgt = np.nonzero(~np.eye(n, dtype=bool))
        t = np.einsum("mij,mj->mi", w2c[obs], p[tgt] - centres[obs])          # (M,3)
        r_ct = w2c[obs] @ rot[tgt]                                             # (M,3,3)
        shape = np.einsum("mij,j,mkj->mik", r_ct, self.semi ** 2, r_ct)        # A^-1
        extent_z = np.sqrt(shape[:, 2, 2])
        front = t[:, 2] - extent_z > self.params.near_m
        return obs[front], tgt[front], t[front], r_ct[front], shape[front]

    def outline_ellipses(self, t: np.ndarray, r_ct: np.ndarray):
        """Image ellipse (centre (M,2), semi-axes (M,2), angle [deg] (M,)) of each ellipsoid in
        drawing coordinates, from the tangent cone C = A t t^T A - (t^T A t - 1) A."""
        a_mat = np.einsum("mij,j,mkj->mik", r_ct, 1.0 / self.semi ** 2, r_ct)
        at = np.einsum("mij,mj->mi", a_mat, t)
        tat = np.einsum("mi,mi->m", t, at)
        cone = np.einsum("mi,mj->mij", at, at) - (tat - 1.0)[:, None, None] * a_mat
        conic = self.k_draw_inv.T @ cone @ self.k_draw_inv
        q = conic[:, :2, :2]
        lin = conic[:, :2, 2]
        centre = -np.linalg.solve(q, lin[:, :, None])[:, :, 0]
        f_c = conic[:, 2, 2] + np.einsum("mi,mi->m", lin, centre)
        evals, evecs = np.linalg.eigh(-q / f_c[:, None, None])
        axes = 1.0 / np.sqrt(np.maximum(evals, 1e-12))
        angle = np.degrees(np.arctan2(evecs[:, 1, 0], evecs[:, 0, 0]))
        return centre, axes, angle

    def project(self, pts_cam: np.ndarray) -> np.ndarray:
        """(..., 3, K) camera points -> (..., K, 2) drawing coordinates."""
        x, y, z = pts_cam[..., 0, :], pts_cam[..., 1, :], pts_cam[..., 2, :]
        return np.stack([self.focal_px * x / z + self.cx - 0.5,
                         self.focal_px * y / z + self.cy - 0.5], axis=-1)

    # ---- drawing ----

    def _background(self, img: np.ndarray, w2c: np.ndarray) -> None:
        """Walls above the horizon, floor below it (the plane through the camera parallel to the
        floor; direction r looks at the floor when its world-down component is positive)."""
        p = self.params
        a, b, c = (self.k_draw_inv.T @ w2c[:, 2]).tolist()  # floor where a u + b v + c > 0
        w, h = p.width_px, p.height_px
        big = 1e5
        np.copyto(img, self._wall_img)
        if abs(a) + abs(b) < 1e-12:                 # looking straight up or down
            if c > 0:
                np.copyto(img, self._floor_img)
            return
        if abs(b) >= abs(a):               # horizon crosses the left and right borders
            u0, u1 = -1.0, float(w)
            v0, v1 = -(a * u0 + c) / b, -(a * u1 + c) / b
            far = big if b > 0 else -big
            poly = [(u0, v0), (u1, v1), (u1, far), (u0, far)]
        else:                               # steep: crosses the top and bottom borders
            v0, v1 = -1.0, float(h)
            u0, u1 = -(b * v0 + c) / a, -(b * v1 + c) / a
            far = big if a > 0 else -big
            poly = [(u0, v0), (u1, v1), (far, v1), (far, v0)]
        # clipped to +-big (fillPoly clips to the image), in 1/16 px: np.clip and np.rint's
        # values (round() rounds half to even too), without their per-call cost
        pts = [[round(min(max(c, -big), big) * _SCALE) for c in pt] for pt in poly]
        cv2.fillPoly(img, [np.array(pts, np.int32)], self._floor_bgr, cv2.LINE_8, _SHIFT)

    def _draw_blimp(self, img, sysid, ell, quads, t, r_ct) -> None:
        color = self.colors.get(sysid, (40, 40, 40))
        body = color if self.livery == "tinted" else self._envelope_bgr
        cv2.ellipse(img, ell[:2], ell[2:4], ell[4], 0.0, 360.0, body, -1, cv2.LINE_8, _SHIFT)
        if len(quads):
            cv2.fillPoly(img, quads, color, cv2.LINE_8, _SHIFT)
        if sysid in self._markers:
            self._draw_markers(img, sysid, t, r_ct)

    def _draw_markers(self, img, sysid, t, r_ct) -> None:
        """ArUco marker on both sides of the band (planar patch tangent at y = +-D/2)."""
        half = ident.ARUCO_SIZE_M / 2 * 80 / 60      # marker image has a 10 px white margin
        b = ident.ENVELOPE_DIAMETER_M / 2 + 0.002
        marker = self._markers[sysid]
        size = marker.shape[0]
        src = np.float32([[0, 0], [size, 0], [size, size], [0, size]])
        for side in (1.0, -1.0):
            nrm = r_ct @ np.array([0.0, side, 0.0])
            ctr = t + r_ct @ np.array([0.0, side * b, 0.0])
            if nrm @ ctr >= 0.0:
                continue
            # Corners, top-left first as seen from outside the hull: on the +y side the
            # viewer's right is body +x, on the -y side it is body -x; up is body -z.
            corners = np.array([[-side * half, side * b, -half], [side * half, side * b, -half],
                                [side * half, side * b, half], [-side * half, side * b, half]]).T
            dst = self.project(t[:, None] + r_ct @ corners).astype(np.float32) + 0.5
            x0, y0 = np.floor(dst.min(axis=0)).astype(int)
            x1, y1 = np.ceil(dst.max(axis=0)).astype(int)
            h, w = img.shape[:2]
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if x1 <= x0 or y1 <= y0:
                continue
            m = cv2.getPerspectiveTransform(src, dst - np.float32([x0, y0]))
            roi = img[y0:y1, x0:x1]
            warped = cv2.warpPerspective(marker, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR)
            mask = cv2.warpPerspective(np.full_like(marker, 255), m, (x1 - x0, y1 - y0))
            gray = cv2.cvtColor(warped, cv2.COLOR_GRAY2BGR)
            np.copyto(roi, gray, where=(mask > 127)[:, :, None])

    def render(self, p: np.ndarray, rot: np.ndarray, which: list[int] | None = None) -> None:
        """Render the frames of every camera (or those in `which`) for the given poses."""
        if self.canvas is not None:
            self._render_through_lens(p, rot, which)
            return
        centres, w2c = self.camera_poses(p, rot)
        obs, tgt, t, r_ct, _ = self._pair_geometry(p, rot, centres, w2c)
        w, h = self.params.width_px, self.params.height_px
        draws: list[list[tuple]] = [[] for _ in range(self.n)]
        if len(obs):
            centre, axes, angle = self.outline_ellipses(t, r_ct)
            reach = axes.max(axis=1)
            # Pairs whose outline misses the image are skipped (bounding circle of the ellipse).
            vis = ((centre[:, 0] + reach > -1) & (centre[:, 0] - reach < w)
                   & (centre[:, 1] + reach > -1) & (centre[:, 1] - reach < h))
            order = np.nonzero(vis)[0]
            order = order[np.lexsort((-t[order, 2], obs[order]))]    # by camera, far to near
            if len(order):
                obs, tgt, t, r_ct = obs[order], tgt[order], t[order], r_ct[order]
                ell_i = np.rint(np.column_stack([centre[order], np.minimum(axes[order], 1e5)])
                                * _SCALE).astype(np.int64).tolist()
                angles = angle[order].tolist()
                quads = None
                if self.livery == "band":
                    mid = t[:, :, None] + r_ct @ self.band_mid                    # (M,3,S)
                    facing = np.einsum("mik,mik->mk", r_ct @ self.band_nrm, mid) < 0.0
                    pix = self.project(t[:, :, None] + r_ct @ self.band_pts)      # (M,2S,2)
                    quads = np.rint(pix[:, self.quad_idx] * _SCALE).astype(np.int32)
                for m, (k, j) in enumerate(zip(obs.tolist(), tgt.tolist(), strict=True)):
                    e = ell_i[m]
                    q = quads[m][facing[m]] if quads is not None else ()
                    draws[k].append((self.sysids[j], (e[0], e[1], e[2], e[3], angles[m]), q, m))
        targets = [k for k in (range(self.n) if which is None else which)
                   if k not in self.faults]
        pad = self._noise_pad
        picks = self.rng.integers(0, len(self._noise) * pad * pad, self.n).tolist()
        for k in targets:
            img = self.frames[k]
            self._background(img, w2c[k])
            for sysid, ell, q, m in draws[k]:
                self._draw_blimp(img, sysid, ell, q, t[m], r_ct[m])
            if self.params.noise_sigma > 0:
                b, rest = divmod(picks[k], pad * pad)
                dy, dx = divmod(rest, pad)
                np.add(img, self._noise[b, dy:dy + h, dx:dx + w], out=img)
        self.frame_index += 1

    def _render_through_lens(self, p: np.ndarray, rot: np.ndarray,
                             which: list[int] | None) -> None:
        self.canvas.faults = self.faults
        self.canvas.render(p, rot, which)
        h, w = self.params.height_px, self.params.width_px
        pad = self._noise_pad
        picks = self.rng.integers(0, len(self._noise) * pad * pad, self.n).tolist()
        for k in (range(self.n) if which is None else which):
            if k in self.faults:
                continue
            img = self.frames[k]
            cv2.remap(self.canvas.frames[k], *self.maps, cv2.INTER_LINEAR, dst=img)
            if self.params.noise_sigma > 0:
                b, rest = divmod(picks[k], pad * pad)
                dy, dx = divmod(rest, pad)
                np.add(img, self._noise[b, dy:dy + h, dx:dx + w], out=img)
        self.frame_index += 1


def camera_matrix(params: CameraParams) -> np.ndarray:
    """The pinhole's intrinsics, principal point (W/2, H/2) with pixel edges at integers."""
    f = params.focal_px
    return np.array([[f, 0.0, params.width_px / 2.0], [0.0, f, params.height_px / 2.0],
                     [0.0, 0.0, 1.0]])


def undistort_normalized(pts_px: np.ndarray, params: CameraParams) -> np.ndarray:
    """(K, 2) image points (edges at integers) of the lens -> (K, 2) normalised pinhole
    coordinates x / z, y / z (OpenCV's iterative inverse, run to convergence)."""
    pts = np.asarray(pts_px, np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    return cv2.undistortPointsIter(pts, camera_matrix(params), np.array(params.distortion,
                                   np.float64), None, None, crit).reshape(-1, 2)


def lens_maps(params: CameraParams) -> tuple[tuple[np.ndarray, np.ndarray], CameraParams]:
    """For a distorting lens: the remap tables from its image to a pinhole canvas of
    LENS_SUPERSAMPLE times its focal length, and that canvas's CameraParams (no distortion, no
    noise, wide enough for the rays of every pixel of the lens's image, a 2 px margin). Pixel
    (i, j) of the lens's image shows the ray through its centre (i + 0.5, j + 0.5)."""
    w, h = params.width_px, params.height_px
    f = params.focal_px * LENS_SUPERSAMPLE
    jj, ii = np.mgrid[0:h, 0:w]
    xy = undistort_normalized(np.column_stack([ii.ravel() + 0.5, jj.ravel() + 0.5]), params)
    half_w = int(np.ceil(f * np.abs(xy[:, 0]).max())) + 2
    half_h = int(np.ceil(f * np.abs(xy[:, 1]).max())) + 2
    canvas = replace(params, width_px=2 * half_w, height_px=2 * half_h,
                     hfov_rad=2.0 * math.atan(half_w / f), distortion=(), noise_sigma=0.0)
    map_x = (f * xy[:, 0] + half_w - 0.5).astype(np.float32).reshape(h, w)
    map_y = (f * xy[:, 1] + half_h - 0.5).astype(np.float32).reshape(h, w)
    return (map_x, map_y), canvas
