"""Finds starting formations for the UI's switch tests: seeds of scenario "random" (3 blimps) in
which blimps 1 and 2 see each other in every frame (after a JPEG round trip, as over MJPEG) and
blimp 1 cannot see blimp 3 (not detected, > 55 deg off its nose). Uses the in-process World and
the ground station's own detectors. A tool, not a test:
  .venv/bin/python -m tests.ui.seeds [FIRST LAST]
"""

from __future__ import annotations

import math
import sys

import cv2
import numpy as np

from groundstation.app import Pipeline
from groundstation.config import sitl_config
from sitl.world import World


def bearing_deg(world: World, observer: int, target: int) -> float:
    po, pt = world.pose(observer), world.pose(target)
    yaw = po["yaw_rad"]
    cam = po["position_m"][:2] + 0.41 * np.array([math.cos(yaw), math.sin(yaw)])
    d = pt["position_m"][:2] - cam
    b = math.atan2(d[1], d[0]) - yaw
    return math.degrees((b + math.pi) % (2 * math.pi) - math.pi)


def visibility(seed: int, frames: int = 10) -> dict[tuple[int, int], int]:
    """(observer, target) -> frames out of `frames` in which observer detects target."""
    world = World(3, seed=seed, scenario="random", firmware=False)
    pipeline = Pipeline(sitl_config(3))
    counts: dict[tuple[int, int], int] = {}
    try:
        for _ in range(frames):
            world.step(0.1)
            for s in (1, 2, 3):
                frame, _ = world.camera_frame(s)
                jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 80])[1]
                for d in pipeline.on_frame(s, world.time_us * 1e-6, cv2.imdecode(jpeg, 1)):
                    counts[(s, d.sysid)] = counts.get((s, d.sysid), 0) + 1
        counts[(0, 0)] = int(abs(bearing_deg(world, 1, 3)))
    finally:
        world.close()
    return counts


def main(argv: list[str]) -> None:
    first, last = (int(argv[0]), int(argv[1])) if len(argv) == 2 else (0, 400)
    for seed in range(first, last):
        v = visibility(seed)
        if v.get((1, 2), 0) == 10 and v.get((2, 1), 0) == 10 and not v.get((1, 3)) \
                and v[(0, 0)] > 55:
            print(f"seed {seed}: 1 <-> 2 mutual, 1 blind to 3 ({v[(0, 0)]} deg off its nose)",
                  flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
