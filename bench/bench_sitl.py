"""Real-time factor of the simulator in lockstep (simulated seconds per wall second) for 1, 3 and
10 blimps, real firmware in the loop, every camera rendering at 30 fps, on one core (issue 18 bar:
>= 50x for 3 blimps, goal 100x; issue 4's >= 5x for 10), and where the time goes (physics,
firmware ticks with sensors and radio, cameras, the rest), in milliseconds per simulated second.
One result line.
Times are this process's CPU time (time.process_time: equal to wall time on an idle core, and not
inflated when other jobs share the machine); the wall-clock factor is printed beside it.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402

from sitl.world import World  # noqa: E402


def measure(n: int, sim_s: float) -> tuple[float, dict[str, float]]:
    world = World(n, seed=1, scenario="ring", radio="wifi")
    world.step(1.0)                                   # warm-up (boot, first frames)
    spent = {"physics": 0.0, "firmware": 0.0, "cameras": 0.0}

    def timed(obj, name, label):
        inner = getattr(obj, name)

        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[label] += time.process_time() - t0
        setattr(obj, name, wrapper)

    t0, w0 = time.process_time(), time.perf_counter()
    world.step(sim_s)
    plain = time.process_time() - t0                  # the real-time factor, unwrapped
    wall = time.perf_counter() - w0
    timed(world.af, "step", "physics")
    timed(world, "_firmware_tick", "firmware")
    timed(world.cameras, "render", "cameras")
    t0 = time.process_time()
    world.step(sim_s)
    total = time.process_time() - t0
    world.close()
    parts = {k: v / sim_s * 1e3 for k, v in spent.items()}
    parts["other"] = total / sim_s * 1e3 - sum(parts.values())
    return sim_s / plain, sim_s / wall, parts


def main() -> int:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)
    results = {n: measure(n, s) for n, s in ((1, 10.0), (3, 10.0), (10, 4.0))}
    rtf = "; ".join(
        f"{n} blimp{'s' if n > 1 else ''} {r:.1f}x (wall {rw:.1f}x; "
        + " ".join(f"{k} {v:.0f}" for k, v in parts.items()) + ")"
        for n, (r, rw, parts) in results.items())
    print(f"bench_sitl: real-time factor, lockstep, firmware in the loop, cameras 30 fps, 1 core "
          f"(bar: 3 >= 50x, 10 >= 5x): {rtf} [CPU ms per simulated s]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
