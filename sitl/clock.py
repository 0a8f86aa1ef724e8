"""The simulator's clock (one abstraction for lockstep and real time, STYLE.md): the world always
advances in fixed simulated steps (lockstep, deterministic); a clock only decides how long the
caller waits between steps. speedup = inf: as fast as the CPU allows; speedup = 1: real time;
speedup = X: X simulated seconds per wall second, when the CPU keeps up (`behind_s` says by how
much it does not). Pacing never changes what is simulated, only when (DESIGN.md contract 5).
"""

from __future__ import annotations

import math
import time


def parse_speedup(text: str) -> float:
    """'max' -> inf, else a positive number ('20', '1', '0.5')."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"speedup must be a positive number or 'max', got {text!r}")
    return value


class Clock:
    def __init__(self, speedup: float = 1.0, wall=time.monotonic, sleep=time.sleep):
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = speedup
        self._wall = wall
        self._sleep = sleep
        self._start_wall = wall()
        self._start_sim_us = 0
        self.behind_s = 0.0

    def restart(self, sim_time_us: int) -> None:
        self._start_wall = self._wall()
        self._start_sim_us = sim_time_us

    def wait_until(self, sim_time_us: int) -> None:
        """Sleep until the wall clock reaches the moment for sim_time_us (no-op at max speed)."""
        if math.isinf(self.speedup):
            return
        target = self._start_wall + (sim_time_us - self._start_sim_us) * 1e-6 / self.speedup
        delay = target - self._wall()
        if delay > 0:
            self._sleep(delay)
            self.behind_s = 0.0
        else:
            self.behind_s = -delay

    def real_time_factor(self, sim_time_us: int) -> float:
        elapsed = self._wall() - self._start_wall
        return (sim_time_us - self._start_sim_us) * 1e-6 / elapsed if elapsed > 0 else 0.0
