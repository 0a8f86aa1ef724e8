"""Per-blimp nose cameras: pinhole (default 320x240, 70 deg horizontal FOV) looking along body x,
rendering the room (floor below the horizon, walls above) and the other blimps as in
sitl/identity.py: each envelope is the exact perspective outline of its ellipsoid (the conic of
the tangent cone), the colour band is its front-facing surface quads, drawn far to near (painter's
order) so nearer blimps occlude farther ones; then additive Gaussian image noise. The geometry of
every (observer, target) pair is computed in one batch; only cv2 drawing calls are per pair.
Pixel coordinates: pixel edges at integers, principal point (W/2, H/2), as paper eqs (1)-(3) use.
"""

from __future__ import annotations

import cv2
import numpy as np

from sitl import identity as ident
from sitl.params import CameraParams

_SHIFT = 4                      # cv2 sub-pixel bits for drawing
_SCALE = float(1 << _SHIFT)
_BAND_SEGMENTS = 48
# camera = PERM @ body: camera x right = body y, y down = body z, z forward = body x.
PERM = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


class Cameras:
    """The cameras of N blimps (one image buffer each, BGR uint8)."""

    def __init__(self, params: CameraParams, n: int, rng: np.random.Generator,
                 sysids: list[int] | None = None, livery: str = "band"):
        if livery not in ("band", "tinted"):
            raise ValueError(f"livery must be 'band' or 'tinted', got {livery!r}")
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
        self._wall_img[:] = params.wall_bgr
        self._floor_img = np.empty((h, w, 3), np.uint8)
        self._floor_img[:] = params.floor_bgr
        self.frame_index = 0
        self.period_us = int(round(1e6 / params.fps))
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
        self.colors = {k: ident.IDENTITIES[k].bgr if k in ident.IDENTITIES else (0, 0, 0)
                       for k in self.sysids}
        # Noise bank: signed noise split into positive and negative parts (uint8), drawn from
        # the seeded generator once; each frame adds a randomly chosen, randomly shifted tile.
        self._noise_pad = 16
        bank = 4
        sigma = params.noise_sigma
        raw = rng.normal(0.0, sigma, (bank, h + self._noise_pad, w + self._noise_pad, 3))
        raw = np.clip(np.rint(raw), -255, 255)
        self._noise_pos = np.ascontiguousarray(np.clip(raw, 0, 255).astype(np.uint8))
        self._noise_neg = np.ascontiguousarray(np.clip(-raw, 0, 255).astype(np.uint8))
        self._markers = {}
        if params.aruco:
            dic = cv2.aruco.getPredefinedDictionary(ident.ARUCO_DICT)
            for k in self.sysids:
                if k < 50:
                    img = cv2.aruco.generateImageMarker(dic, k, 60, borderBits=1)
                    self._markers[k] = cv2.copyMakeBorder(img, 10, 10, 10, 10,
                                                          cv2.BORDER_CONSTANT, value=255)

    # ---- geometry ----

    def camera_poses(self, p: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) camera centres [m] world, (N,3,3) world-to-camera rotations."""
        centres = p + np.einsum("nij,j->ni", rot, np.asarray(self.params.position_m, float))
        w2c = PERM @ np.transpose(rot, (0, 2, 1))
        return centres, w2c

    def pair_geometry(self, p: np.ndarray, rot: np.ndarray):
        """Batch geometry of every (observer, target) pair with the target fully in front."""
        n = self.n
        centres, w2c = self.camera_poses(p, rot)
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
        np.copyto(img, self._wall_img)
        down_cam = w2c[:, 2]                       # world down in camera axes
        line = self.k_draw_inv.T @ down_cam        # image line: l . (u, v, 1) > 0 is the floor
        w, h = p.width_px, p.height_px
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        vals = corners @ line[:2] + line[2]
        if np.all(vals <= 0):
            return
        if np.all(vals > 0):
            np.copyto(img, self._floor_img)
            return
        poly = []
        for i in range(4):
            j = (i + 1) % 4
            if vals[i] > 0:
                poly.append(corners[i])
            if (vals[i] > 0) != (vals[j] > 0):
                s = vals[i] / (vals[i] - vals[j])
                poly.append(corners[i] + s * (corners[j] - corners[i]))
        pts = np.rint(np.array(poly) * _SCALE).astype(np.int32)
        cv2.fillPoly(img, [pts], p.floor_bgr, cv2.LINE_8, _SHIFT)

    def _draw_blimp(self, img, sysid, centre, axes, angle, t, r_ct) -> None:
        color = self.colors.get(sysid, (0, 0, 0))
        body = color if self.livery == "tinted" else ident.ENVELOPE_BGR
        ax = np.minimum(axes, 1e5)
        cv2.ellipse(img, (int(round(centre[0] * _SCALE)), int(round(centre[1] * _SCALE))),
                    (int(round(ax[0] * _SCALE)), int(round(ax[1] * _SCALE))), float(angle),
                    0.0, 360.0, body, -1, cv2.LINE_8, _SHIFT)
        if self.livery == "tinted":
            return
        mid = t[:, None] + r_ct @ self.band_mid
        nrm = r_ct @ self.band_nrm
        facing = np.einsum("ik,ik->k", nrm, mid) < 0.0
        if not facing.any():
            return
        pix = self.project(t[:, None] + r_ct @ self.band_pts)
        quads = np.rint(pix[self.quad_idx[facing]] * _SCALE).astype(np.int32)
        cv2.fillPoly(img, list(quads), color, cv2.LINE_8, _SHIFT)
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
            # Corners (top-left first as seen from outside the hull): x along -side*body x.
            corners = np.array([[side * half, side * b, -half], [-side * half, side * b, -half],
                                [-side * half, side * b, half], [side * half, side * b, half]]).T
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
        obs, tgt, t, r_ct, _ = self.pair_geometry(p, rot)
        centre, axes, angle = self.outline_ellipses(t, r_ct) if len(obs) else (None, None, None)
        _, w2c = self.camera_poses(p, rot)
        w, h = self.params.width_px, self.params.height_px
        # Pairs whose outline misses the image are skipped (bounding box of the ellipse).
        reach = axes.max(axis=1) if len(obs) else None
        targets = range(self.n) if which is None else which
        pad = self._noise_pad
        for k in targets:
            img = self.frames[k]
            self._background(img, w2c[k])
            if len(obs):
                sel = np.nonzero(obs == k)[0]
                sel = sel[np.argsort(-t[sel, 2], kind="stable")]          # far to near
                for m in sel:
                    cx, cy = centre[m]
                    r = reach[m]
                    if cx + r < -1 or cx - r > w or cy + r < -1 or cy - r > h:
                        continue
                    self._draw_blimp(img, self.sysids[tgt[m]], centre[m], axes[m], angle[m],
                                     t[m], r_ct[m])
            if self.params.noise_sigma > 0:
                b = int(self.rng.integers(len(self._noise_pos)))
                dx, dy = (int(v) for v in self.rng.integers(0, pad, 2))
                cv2.add(img, self._noise_pos[b, dy:dy + h, dx:dx + w], dst=img)
                cv2.subtract(img, self._noise_neg[b, dy:dy + h, dx:dx + w], dst=img)
        self.frame_index += 1
