"""Ground-truth log of a World (poses, velocities, rotor states, collisions) as one CSV file, for
metrics and plots; the ground station's control path never reads it. Values are written with a
fixed format from simulated state only (no wall-clock time), so a lockstep run gives the same
bytes at any speed-up (DESIGN.md contract 5). Rows: `pose,...` and `collision,...` (see HEADER).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitl.frames import quat_to_euler

HEADER = ("# blimp-sitl ground truth; world NED (origin at a floor corner), body FRD, SI, rad\n"
          "# pose,time_us,sysid,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,vn_m_s,ve_m_s,vd_m_s,"
          "p_rad_s,q_rad_s,r_rad_s,rotor0,rotor1,rotor2,rotor3\n"
          "# collision,time_us,sysid,other,speed_m_s\n")


class TruthLog:
    def __init__(self, path: str | Path, world):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", encoding="ascii", newline="\n")
        self._world = world
        self._f.write(HEADER)
        self._f.write(f"# blimps={world.n} seed={world.seed} scenario={world.scenario} "
                      f"radio={world.radio_params.name} dt_us={world.dt_us}\n")

    def poses(self, time_us: int) -> None:
        af = self._world.af
        rows = np.concatenate([af.p, quat_to_euler(af.q), af.velocity_world(), af.w,
                               af.rotor_state], axis=1)
        lines = []
        for k in range(af.n):
            vals = ",".join(f"{v:.6f}" for v in rows[k])
            lines.append(f"pose,{time_us},{self._world.sysids[k]},{vals}\n")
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
