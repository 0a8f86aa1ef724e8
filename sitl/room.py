"""The room (floor, ceiling, four walls) and collisions: each hull is its envelope ellipsoid plus
the gondola's lowest point against the six planes, and three spheres along the axis against the
other blimps. A contact pushes the hull out, reverses its normal velocity times the restitution,
and is reported once when it starts (rising edge), with the time, the blimp and what it hit.
Two blimps are in contact while their hulls overlap (this test); `contact_s` adds up how long.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.airframe import Airframes
from sitl.params import RoomParams

SURFACES = ("floor", "ceiling", "wall_x0", "wall_x1", "wall_y0", "wall_y1")


@dataclass(frozen=True)
class Collision:
    time_us: int
    blimp: int            # index 0..N-1 (MAVLink system id = index + 1)
    other: str            # a surface name or "blimp:<index>"
    speed_m_s: float      # closing speed along the contact normal


class Room:
    def __init__(self, params: RoomParams, n: int):
        self.params = params
        self.n = n
        self._in_contact = np.zeros((n, 6), bool)
        self._in_contact_any = False
        self._pair_contact = np.zeros((n, n), bool)
        self._pair_since_us = np.zeros((n, n), np.int64)
        self.contact_us = np.zeros((n, n), np.int64)   # ended contact time per pair (symmetric)
        self._reach_m: float | None = None
        self._next_check_us = 0

    def resolve(self, af: Airframes, time_us: int) -> list[Collision]:
        if self._reach_m is None:
            a, b, _ = af.params.semi_axes_m
            self._reach_m = max(a, b, float(np.linalg.norm(af.params.gondola_bottom_m))) + 0.01
            r = self._reach_m
            self._inner_lo = np.array([r, r, -self.params.height_m + r])
            self._inner_hi = np.array([self.params.length_m - r, self.params.width_m - r, -r])
        events: list[Collision] = []
        if time_us < self._next_check_us:
            return events
        # Bounding spheres first: a hull whose sphere (radius _reach_m) is clear of every wall
        # cannot touch one (every penetration depth is negative), so the exact test runs only
        # when some sphere reaches a wall or a wall contact has to be ended.
        gap = self._wall_gap(af)
        walls = gap <= 0.0 or self._in_contact_any
        if walls:
            events = self._walls(af, time_us)
        if af.n > 1:
            events += self._pairs(af, time_us)
        # Clearance: how far any hull's bounding sphere is from a wall or another hull. Nothing
        # can touch before the fastest blimp (plus a 1 m/s margin for its acceleration) closes
        # it, so the next check waits that long: exact contacts, far fewer checks.
        if walls or self._pair_contact.any():      # a contact may have moved a hull
            gap = self._wall_gap(af)
        if af.n > 1:
            d = af.p[:, None, :] - af.p[None, :, :]
            dist2 = np.sum(d * d, axis=2)
            np.fill_diagonal(dist2, np.inf)
            gap = min(gap, float(np.sqrt(dist2.min())) - 2 * self._reach_m)
        if gap > 0.0 and not events:
            speed = float(np.sqrt(np.max(np.sum(af.nu[:, :3] ** 2, axis=1))))
            self._next_check_us = time_us + int(gap / (2.0 * speed + 1.0) * 1e6)
        else:
            self._next_check_us = time_us
        return events

    def _wall_gap(self, af: Airframes) -> float:
        """How far the nearest hull's bounding sphere is from a wall [m] (<= 0: it reaches)."""
        return min(float(np.min(af.p - self._inner_lo)), float(np.min(self._inner_hi - af.p)))

    def _walls(self, af: Airframes, time_us: int) -> list[Collision]:
        a, b, c = af.params.semi_axes_m
        axes2 = np.array([a * a, b * b, c * c])
        # Extent of the ellipsoid along world axis k: sqrt(sum((R^T e_k)^2 * axes^2)).
        ext = np.sqrt(np.einsum("nkj,j->nk", af.rot ** 2, axes2))
        gond = np.einsum("nij,j->ni", af.rot, np.asarray(af.params.gondola_bottom_m))
        hi = np.maximum(ext, gond)           # reach towards +x, +y, +z (floor is +z)
        lo = np.maximum(ext, -gond)
        room = self.params
        # Penetration depth per surface (> 0: inside the wall), and its inward normal.
        pen = np.stack([af.p[:, 2] + hi[:, 2],                 # floor at z = 0
                        -room.height_m - (af.p[:, 2] - lo[:, 2]),  # ceiling at z = -H
                        lo[:, 0] - af.p[:, 0],
                        af.p[:, 0] + hi[:, 0] - room.length_m,
                        lo[:, 1] - af.p[:, 1],
                        af.p[:, 1] + hi[:, 1] - room.width_m], axis=1)
        contact = pen > 0.0
        events: list[Collision] = []
        if contact.any():
            normals = np.array([[0, 0, 1], [0, 0, -1], [-1, 0, 0], [1, 0, 0], [0, -1, 0],
                                [0, 1, 0]], float)      # direction into the surface
            vw = af.velocity_world()
            for i, s in zip(*np.nonzero(contact), strict=True):
                nrm = normals[s]
                af.p[i] -= pen[i, s] * nrm
                vn = float(vw[i] @ nrm)
                if vn > 0.0:
                    vw[i] -= (1.0 + af.params.restitution) * vn * nrm
                if not self._in_contact[i, s]:
                    events.append(Collision(time_us, int(i), SURFACES[s], max(vn, 0.0)))
            af.v = np.einsum("nji,nj->ni", af.rot, vw)
        self._in_contact = contact
        self._in_contact_any = bool(contact.any())
        return events

    def _pairs(self, af: Airframes, time_us: int) -> list[Collision]:
        a, b, _ = af.params.semi_axes_m
        d = af.p[:, None, :] - af.p[None, :, :]
        near = np.sum(d * d, axis=2) < (2 * a) ** 2
        events: list[Collision] = []
        if np.count_nonzero(near) == af.n and not self._pair_contact.any():
            return events                   # only the diagonal: nobody near anybody
        np.fill_diagonal(near, False)
        contact = np.zeros_like(self._pair_contact)
        if near.any():
            xs = np.array([-0.6 * a, 0.0, 0.6 * a])
            radii = b * np.sqrt(1.0 - (xs / a) ** 2)
            centres = af.p[:, None, :] + xs[None, :, None] * af.rot[:, None, :, 0]
            vw = af.velocity_world()
            for i, j in zip(*np.nonzero(np.triu(near)), strict=True):
                sep = centres[i][:, None, :] - centres[j][None, :, :]
                dist = np.linalg.norm(sep, axis=2)
                overlap = radii[:, None] + radii[None, :] - dist
                k, m = np.unravel_index(np.argmax(overlap), overlap.shape)
                if overlap[k, m] <= 0.0:
                    continue
                nrm = sep[k, m] / max(dist[k, m], 1e-9)          # from j towards i
                af.p[i] += 0.5 * overlap[k, m] * nrm
                af.p[j] -= 0.5 * overlap[k, m] * nrm
                closing = float((vw[j] - vw[i]) @ nrm)
                if closing > 0.0:
                    impulse = 0.5 * (1.0 + af.params.restitution) * closing * nrm
                    vw[i] += impulse
                    vw[j] -= impulse
                contact[i, j] = contact[j, i] = True
                if not self._pair_contact[i, j]:
                    events.append(Collision(time_us, int(i), f"blimp:{j}", max(closing, 0.0)))
                    events.append(Collision(time_us, int(j), f"blimp:{i}", max(closing, 0.0)))
            af.v = np.einsum("nji,nj->ni", af.rot, vw)
        started, ended = contact & ~self._pair_contact, self._pair_contact & ~contact
        self._pair_since_us[started] = time_us
        self.contact_us[ended] += time_us - self._pair_since_us[ended]
        self._pair_contact = contact
        return events

    def contact_s(self, time_us: int) -> float:
        """Total time two hulls have touched (summed over pairs), up to time_us [s]."""
        open_us = np.where(self._pair_contact, time_us - self._pair_since_us, 0)
        return float(np.triu(self.contact_us + open_us, 1).sum()) * 1e-6
