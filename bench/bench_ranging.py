"""Ranging accuracy of the detector + eqs (1)-(3) on the simulator's camera frames (the
measurement behind docs/groundstation.md's "worst error 3.5 % over 1-3 m, tinted livery, any
yaw"): one target at 1.0-3.0 m (0.25 m steps), bearings -0.4..0.4 rad, the target's yaw every
15 deg, each frame as rendered and through JPEG (quality 85, as a camera streams it). Prints
one line: the worst and the RMS distance error of the detections taken as ranges (not
clipped). Bar: worst <= 3.5 %.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.config import sitl_config  # noqa: E402
from groundstation.estimate import relative_position  # noqa: E402
from groundstation.vision import BlimpDetector, targets_for  # noqa: E402

DISTANCES_M = [1.0 + 0.25 * k for k in range(9)]
BEARINGS_RAD = [-0.4, -0.2, 0.0, 0.2, 0.4]
YAWS_RAD = [math.radians(15 * k) for k in range(24)]


def frames(livery: str = "tinted"):
    """(distance, frame) for every pose, rendered by sitl.camera."""
    from sitl.camera import Cameras
    from sitl.frames import euler_to_quat, quat_to_rotmat
    from sitl.params import CameraParams

    params = CameraParams()
    cams = Cameras(params, 2, np.random.default_rng(3), [1, 2], livery)
    observer = np.array([5.0, 4.0, -1.2])
    camera = observer + np.array(params.position_m)
    for d in DISTANCES_M:
        for b in BEARINGS_RAD:
            for yaw in YAWS_RAD:
                target = camera + [d * math.cos(b), d * math.sin(b), 0.05]
                cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
                    np.zeros(2), np.zeros(2), np.array([0.0, b + yaw]))))
                yield d, cams.frames[0].copy()


def main() -> None:
    cv2.setNumThreads(1)
    cfg = sitl_config(2, tinted=True)
    cal = cfg.blimp(1).calibration
    det = BlimpDetector(targets_for(1, cfg.blimps))
    errors, missed, poses = [], 0, 0
    for d, frame in frames():
        jpeg = cv2.imdecode(cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 85])[1],
                            cv2.IMREAD_COLOR)
        for img in (frame, jpeg):
            poses += 1
            found = [x for x in det.detect(img) if x.sysid == 2 and not x.clipped]
            if not found:
                missed += 1
                continue
            errors.append(abs(relative_position(found[0], cal).distance_m - d) / d)
    e = np.array(errors)
    rms = float(np.sqrt((e * e).mean()))
    print(f"ranging: worst distance error {100 * e.max():.2f} %, RMS {100 * rms:.2f} % "
          f"over {len(e)} of {poses} frames (tinted, 1-3 m, any yaw, raw and JPEG; "
          f"{missed} without an unclipped detection) (bar: worst <= 3.5 %)")


if __name__ == "__main__":
    main()
