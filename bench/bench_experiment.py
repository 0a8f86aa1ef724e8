"""Throughput of the Table I experiment (sitl/experiment.py): full lockstep trials (firmware in the
loop, every camera at 30 fps, the ground-station pipeline), the default course, paired seeds in
both conditions, over 2 local processes. Prints one line: wall seconds per trial (mean over
trials, each on one core; issue 18 bar: <= 1.9 s, the same results bit for bit), simulated
seconds per trial, and trials per minute on 2 cores. A trial's wall_s counts the trial only: the
campaign runs `make fw-sitl` once and each worker does its imports as it starts.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sitl import experiment as ex  # noqa: E402

TRIALS_PER_CONDITION = 2
JOBS = 2


def main() -> int:
    specs = ex.specs_for(TRIALS_PER_CONDITION, 1, "both", ex.Variant())
    t0 = time.perf_counter()
    results = ex.run_many(specs, jobs=JOBS, progress=False)
    wall = time.perf_counter() - t0
    per_trial = sum(r.wall_s for r in results) / len(results)
    sim = sum(float(r.columns["t_s"][-1]) for r in results) / len(results)
    print(f"experiment: {per_trial:.1f} s wall per trial on one core (bar: <= 1.9 s; "
          f"{sim:.0f} simulated s, "
          f"{sim / per_trial:.1f}x real time), {len(results) / wall * 60:.1f} trials/min on "
          f"{JOBS} cores ({len(results)} trials in {wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
