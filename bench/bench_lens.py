"""Ranging through a wide lens (issue 20, lens calibration): the simulator's "wide120" lens
(640 x 480, about 121 deg, barrel distortion) is calibrated by `blimp-gs calibrate --chessboard`'s
code on 40 simulated chessboard frames; then one blimp at 1.0-3.0 m (0.25 m steps), bearings
-0.8..0.8 rad (the lens's edges), its yaw every 30 deg, each frame through JPEG, is ranged by
the detector and eqs (1)-(3) with that calibration (detections undistorted), with the true
focal length and no distortion, and with the nominal pinhole of a 120 deg camera. Prints one
line: worst and RMS range error of each. Bar: calibrated worst <= 5 %.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.config import Calibration, sitl_config  # noqa: E402
from groundstation.estimate import relative_position  # noqa: E402
from groundstation.lens import calibrate_chessboard, undistort_detection  # noqa: E402
from groundstation.vision import BlimpDetector, targets_for  # noqa: E402
from sitl.camera import Cameras  # noqa: E402
from sitl.chessboard import chessboard_frames  # noqa: E402
from sitl.frames import euler_to_quat, quat_to_rotmat  # noqa: E402
from sitl.params import lens_preset  # noqa: E402


def main() -> None:
    cv2.setNumThreads(1)
    lens = lens_preset("wide120")
    fit = calibrate_chessboard(chessboard_frames(lens, 40, np.random.default_rng(1)), (9, 6),
                               0.04)
    cals = {"chessboard": fit.calibration,
            "focal only": replace(fit.calibration, distortion=()),
            "nominal pinhole": Calibration(320.0 / math.tan(math.radians(60.0)), (320.0, 240.0),
                                           (640, 480))}
    cams = Cameras(lens, 2, np.random.default_rng(3), [1, 2], "tinted")
    det = BlimpDetector(targets_for(1, sitl_config(2, tinted=True).blimps))
    observer = np.array([5.0, 4.0, -1.2])
    camera = observer + np.array(lens.position_m)
    errors = {k: [] for k in cals}
    poses = missed = 0
    for d in [1.0 + 0.25 * k for k in range(9)]:
        for b in np.linspace(-0.8, 0.8, 9):
            for yaw in [math.radians(30 * k) for k in range(12)]:
                target = camera + d * np.array([math.cos(b), math.sin(b), 0.0])
                cams.render(np.stack([observer, target]), quat_to_rotmat(euler_to_quat(
                    np.zeros(2), np.zeros(2), np.array([0.0, b + yaw]))))
                jpeg = cv2.imdecode(cv2.imencode(".jpg", cams.frames[0],
                                                 [cv2.IMWRITE_JPEG_QUALITY, 85])[1],
                                    cv2.IMREAD_COLOR)
                poses += 1
                found = [x for x in det.detect(jpeg) if x.sysid == 2 and not x.clipped]
                if not found:
                    missed += 1
                    continue
                for name, cal in cals.items():
                    x = undistort_detection(found[0], cal) if cal.distorted else found[0]
                    errors[name].append(abs(relative_position(x, cal).distance_m - d) / d)
    parts = []
    for name, e in errors.items():
        e = np.array(e)
        rms = np.sqrt((e * e).mean())
        parts.append(f"{name} worst {100 * e.max():.1f} % RMS {100 * rms:.1f} %")
    print(f"lens: wide120 ranged over {poses - missed} of {poses} frames (1-3 m, +-0.8 rad, "
          f"JPEG): {'; '.join(parts)}; chessboard fit RMS {fit.rms_px:.2f} px on "
          f"{fit.frames_used} frames (bar: chessboard worst <= 5 %)")


if __name__ == "__main__":
    main()
