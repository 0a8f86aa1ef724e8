"""Named starting situations for a World: where each blimp starts (world NED, CB position) and its
heading. Every scenario is a function of (n, rng, room) so that a seed fixes it completely.
  line      a column heading north, blimp 1 in front, 1.5 m apart (paper: d_setpoint = 1.5 m)
  row       side by side heading north, 1.5 m apart
  triangle  blimp 1 leads, the others behind it left and right, 1.5 m away at +-40 deg, all
            heading north (the leader is outside the followers' field of view: they must search)
  vee       as triangle at +-25 deg, each follower facing the leader (in formation from the start)
  random    random non-overlapping positions and headings in the middle of the room
  ring      on a circle, facing its centre (every blimp sees the others: camera tests)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.params import RoomParams

START_HEIGHT_M = 1.2   # CB height above the floor


@dataclass(frozen=True)
class Start:
    position_m: np.ndarray     # (N, 3) world NED
    yaw_rad: np.ndarray        # (N,)


def _centre(room: RoomParams) -> tuple[float, float]:
    return room.length_m / 2, room.width_m / 2


def line(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    x = cx + 1.5 * (n - 1) / 2 - 1.5 * np.arange(n)
    return Start(np.stack([x, np.full(n, cy), np.full(n, -START_HEIGHT_M)], 1), np.zeros(n))


def row(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    y = cy - 1.5 * (n - 1) / 2 + 1.5 * np.arange(n)
    return Start(np.stack([np.full(n, cx), y, np.full(n, -START_HEIGHT_M)], 1), np.zeros(n))


def triangle(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    pos = [(cx + 1.0, cy)]
    for k in range(1, n):
        rank, side = (k + 1) // 2, (-1.0 if k % 2 else 1.0)
        ang = math.radians(40.0) * side
        pos.append((cx + 1.0 - 1.5 * rank * math.cos(ang), cy + 1.5 * rank * math.sin(ang)))
    p = np.array(pos)
    return Start(np.column_stack([p, np.full(n, -START_HEIGHT_M)]), np.zeros(n))


def vee(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    pos = [(cx + 1.0, cy)]
    for k in range(1, n):
        rank, side = (k + 1) // 2, (-1.0 if k % 2 else 1.0)
        ang = math.radians(25.0) * side
        pos.append((cx + 1.0 - 1.5 * rank * math.cos(ang), cy + 1.5 * rank * math.sin(ang)))
    p = np.array(pos)
    yaw = np.arctan2(p[0, 1] - p[:, 1], p[0, 0] - p[:, 0])
    yaw[0] = 0.0
    return Start(np.column_stack([p, np.full(n, -START_HEIGHT_M)]), yaw)


def random(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        c = np.array([cx, cy]) + rng.uniform(-2.5, 2.5, 2)
        if all(np.linalg.norm(c - q) > 1.2 for q in pts):
            pts.append(c)
    h = rng.uniform(1.0, 1.6, n)
    return Start(np.column_stack([np.array(pts), -h]), rng.uniform(-math.pi, math.pi, n))


def ring(n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    cx, cy = _centre(room)
    radius = max(1.5, 0.5 * n / math.pi)
    ang = 2 * math.pi * np.arange(n) / max(n, 1)
    x, y = cx + radius * np.cos(ang), cy + radius * np.sin(ang)
    return Start(np.stack([x, y, np.full(n, -START_HEIGHT_M)], 1), np.arctan2(cy - y, cx - x))


SCENARIOS = {"line": line, "row": row, "triangle": triangle, "vee": vee, "random": random,
             "ring": ring}


def make(name: str, n: int, rng: np.random.Generator, room: RoomParams) -> Start:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name](n, rng, room)
