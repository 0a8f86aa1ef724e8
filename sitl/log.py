"""Ground-truth log of a World (poses, velocities, rotor states, collisions) as one CSV file, for
metrics and plots; the ground station's control path never reads it. Values are written with a
fixed format from simulated state only (no wall-clock time), so a lockstep run gives the same
bytes at any speed-up (DESIGN.md contract 5). Rows: `pose,...` and `collision,...`
(the format: blimpspec/truth.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blimpspec.truth import HEADER, pose_line, room_line
from sitl.frames import quat_to_euler


class TruthLog:
    def __init__(self, path: str | Path, world):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", encoding="ascii", newline="\n")
        self._world = world
        self._f.write(HEADER)
        room = world.params.room
        self._f.write(room_line(room.length_m, room.width_m, room.height_m))
        self._f.write(f"# blimps={world.n} seed={world.seed} scenario={world.scenario} "
                      f"radio={world.radio_params.name} dt_us={world.dt_us}\n")

    def poses(self, time_us: int) -> None:
        af = self._world.af
        rows = np.concatenate([af.p, quat_to_euler(af.q), af.velocity_world(), af.w,
                               af.rotor_state], axis=1)
        lines = []
        for k in range(af.n):
            lines.append(pose_line(time_us, self._world.sysids[k], rows[k]))
        self._f.write("".join(lines))

    def collisions(self, events) -> None:
        for e in events:
            other = e.other
            if other.startswith("blimp:"):
                other = f"blimp{self._world.sysids[int(other[6:])]}"
            self._f.write(f"collision,{e.time_us},{self._world.sysids[e.blimp]},{other},"
                          f"{e.speed_m_s:.6f}\n")

    def close(self) -> None:
        self._f.close()
