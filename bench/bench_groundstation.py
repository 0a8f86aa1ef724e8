"""Ground-station cost per camera frame at 320x240 (issue 5 benchmark): JPEG decode, detection of
every other blimp (colour band), eqs (1)-(3) + the Kalman filters, and the control step's share;
then how many blimps one core sustains at 30 fps (each camera looks for the N-1 others, so the
cost per frame grows with N). Bars: <= 0.6 ms per frame with 3 blimps (issue 18; goal 0.4 ms;
issue 5's was 2 ms), >= 10 blimps. Times are this thread's CPU time (OpenCV held to one thread),
so a loaded machine inflates them less. Ranging accuracy: bench_ranging.py. Prints one line.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.app import Pipeline  # noqa: E402
from groundstation.config import sitl_config  # noqa: E402
from groundstation.pilot import OperatorCommand, OperatorOutput  # noqa: E402

FPS = 30.0
FRAMES = 300
BAR_S = 0.6e-3   # per frame with 3 blimps (issue 18)


def frames_showing_two_blimps(n: int) -> list[bytes]:
    """JPEG frames from blimp 1's camera with two others in view (the simulator's renderer
    when present, else frames drawn after the visual identity contract)."""
    rng = np.random.default_rng(0)
    out = []
    try:
        from sitl.camera import Cameras
        from sitl.frames import euler_to_quat, quat_to_rotmat
        from sitl.params import CameraParams

        params = CameraParams()
        cams = Cameras(params, n, rng, list(range(1, n + 1)))
        for k in range(20):
            p = np.zeros((n, 3))
            p[:, 0] = np.arange(n) * -3.0 - 10.0  # the rest far behind, out of view
            p[:, 2] = -1.2
            p[0] = [5.0, 4.0, -1.2]
            p[1] = [6.9 + 0.02 * k, 4.3, -1.15]
            p[2] = [7.2, 3.4, -1.25]
            yaw = np.full(n, 0.9)   # the two in view: three-quarter views
            yaw[0] = 0.0            # the observer looks north
            cams.render(p, quat_to_rotmat(euler_to_quat(np.zeros(n), np.zeros(n), yaw)))
            out.append(cv2.imencode(".jpg", cams.frames[0], [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
                       .tobytes())
    except ImportError:
        from tests.groundstation.frames import blank, draw_blimp, hue_bgr

        for k in range(20):
            img = blank(noise_sigma=3.0, seed=k)
            draw_blimp(img, -0.4, 0.0, 1.6 + 0.02 * k, 1.2, hue_bgr(60))
            draw_blimp(img, 0.5, 0.1, 2.0, 2.0, hue_bgr(120))
            out.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes())
    return out


def cost_per_frame(n: int) -> dict[str, float]:
    """Seconds per frame of each stage for a swarm of n blimps (best of 3 runs)."""
    cfg = sitl_config(n)
    jpegs = frames_showing_two_blimps(n)
    best: dict[str, float] = {}
    for _ in range(3):
        pipe = Pipeline(cfg)
        det = pipe.detectors[1]
        tracker = pipe.trackers[1]
        t_dec = t_det = t_est = t_ctl = 0.0
        out = OperatorOutput(OperatorCommand(0.3, 0.0, 0.1))
        for k in range(FRAMES):
            t = k / FPS
            a = time.thread_time()
            frame = cv2.imdecode(np.frombuffer(jpegs[k % len(jpegs)], np.uint8),
                                 cv2.IMREAD_COLOR)
            b = time.thread_time()
            dets = det.detect(frame)
            c = time.thread_time()
            tracker.update(t, dets)
            d = time.thread_time()
            pipe.step(t, out)  # the whole swarm's control step; its share is 1/n per frame
            e = time.thread_time()
            t_dec, t_det, t_est, t_ctl = t_dec + b - a, t_det + c - b, t_est + d - c, \
                t_ctl + (e - d) / n
        run = {"decode": t_dec / FRAMES, "detect": t_det / FRAMES, "estimate": t_est / FRAMES,
               "control": t_ctl / FRAMES}
        run["total"] = sum(run.values())
        if not best or run["total"] < best["total"]:
            best = run
    return best


def main() -> None:
    cv2.setNumThreads(1)  # one core
    costs = {n: cost_per_frame(n) for n in (3, 10)}
    sustained = 0
    for n in range(3, 13):  # the simulator's identity table holds 12
        c = costs.get(n) or cost_per_frame(n)
        costs[n] = c
        if n * FPS * c["total"] <= 1.0:
            sustained = n
        else:
            break
    def parts(c: dict[str, float]) -> str:
        return " + ".join(f"{k} {1e3 * c[k]:.2f}" for k in ("decode", "detect", "estimate",
                                                             "control"))

    c3, c10 = costs[3], costs[10]
    more = "" if sustained < 12 else " (all 12 of the identity table)"
    over = " OVER" if c3["total"] > BAR_S else ""
    print(f"groundstation: {1e3 * c3['total']:.2f} ms per 320x240 frame with 3 blimps "
          f"({parts(c3)}){over} (bar <= {1e3 * BAR_S:.1f} ms, goal 0.4), "
          f"{1e3 * c10['total']:.2f} ms with 10 ({parts(c10)}); one core "
          f"sustains {sustained} blimps at 30 fps{more} (bar >= 10) (CPU time)")


if __name__ == "__main__":
    main()
