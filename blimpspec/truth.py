"""The ground-truth CSV of a simulated flight (written by `blimp-sitl run --log FILE` and by
`blimp-sitl experiment --tlog` as <name>.truth.csv; read by the UI's top view and by `blimp-log
plot` / `metrics`). World NED with the origin at a floor corner, body FRD, SI units, radians.
Comment lines start with '#'; `# camera_x_m=<float>` gives the nose camera's mount ahead of the
centre, `# room_m=<length>,<width>,<height>` the room's box (north, east, up from the corner).
Rows: `pose,time_us,sysid,<POSE_FIELDS>` and `collision,time_us,sysid,other,speed_m_s`.
Truth is for metrics and display: the ground station's control path never reads it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

POSE_FIELDS = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad", "vn_m_s", "ve_m_s",
               "vd_m_s", "p_rad_s", "q_rad_s", "r_rad_s", "rotor0", "rotor1", "rotor2", "rotor3")
HEADER = ("# blimp-sitl ground truth; world NED (origin at a floor corner), body FRD, SI, rad\n"
          "# pose,time_us,sysid," + ",".join(POSE_FIELDS) + "\n"
          "# collision,time_us,sysid,other,speed_m_s\n")
_CAMERA = re.compile(r"^#\s*camera_x_m=([-+0-9.eE]+)\s*$")
_ROOM = re.compile(r"^#\s*room_m=([-+0-9.eE]+),([-+0-9.eE]+),([-+0-9.eE]+)\s*$")


@dataclass(frozen=True)
class TruthPose:
    """One `pose` row."""
    time_us: int
    sysid: int
    values: tuple[float, ...]       # POSE_FIELDS, in order

    @property
    def north_m(self) -> float:
        return self.values[0]

    @property
    def east_m(self) -> float:
        return self.values[1]

    @property
    def height_m(self) -> float:    # above the floor (-z)
        return -self.values[2]

    @property
    def yaw_rad(self) -> float:
        return self.values[5]

    @property
    def rotor(self) -> tuple[float, ...]:   # rotor states (lagged thrust), [-1, 1]
        return self.values[12:16]


def pose_line(time_us: int, sysid: int, values: Iterable[float], exact: bool = False) -> str:
    """A `pose` row: values with 6 decimals, or exactly (repr: each reads back as the same
    float64) when `exact`."""
    text = ",".join(repr(float(v)) if exact else f"{v:.6f}" for v in values)
    return f"pose,{int(time_us)},{sysid},{text}\n"


def camera_line(camera_x_m: float) -> str:
    return f"# camera_x_m={float(camera_x_m)!r}\n"


def parse_pose(line: str) -> TruthPose | None:
    """One `pose` row -> TruthPose; None for any other row or a malformed one."""
    parts = line.strip().split(",")
    if len(parts) < 3 + len(POSE_FIELDS) or parts[0] != "pose":
        return None
    try:
        return TruthPose(int(parts[1]), int(parts[2]),
                         tuple(float(v) for v in parts[3:3 + len(POSE_FIELDS)]))
    except ValueError:
        return None


@dataclass(frozen=True)
class TruthCollision:
    """One `collision` row: a contact starting (each blimp of a pair reports it)."""
    time_us: int
    sysid: int
    other: str                      # a surface name, or "blimp<sysid>"
    speed_m_s: float

    @property
    def with_blimp(self) -> bool:
        return self.other.startswith("blimp")


def parse_collision(line: str) -> TruthCollision | None:
    """One `collision` row -> TruthCollision; None for any other row or a malformed one."""
    parts = line.strip().split(",")
    if len(parts) != 5 or parts[0] != "collision":
        return None
    try:
        return TruthCollision(int(parts[1]), int(parts[2]), parts[3], float(parts[4]))
    except ValueError:
        return None


def parse_camera_x(line: str) -> float | None:
    """The camera mount of a `# camera_x_m=` comment line, else None."""
    m = _CAMERA.match(line)
    return float(m.group(1)) if m else None


def room_line(length_m: float, width_m: float, height_m: float) -> str:
    return f"# room_m={float(length_m)!r},{float(width_m)!r},{float(height_m)!r}\n"


def parse_room(line: str) -> tuple[float, float, float] | None:
    """(length, width, height) [m] of a `# room_m=` comment line: each finite and positive;
    else None."""
    m = _ROOM.match(line)
    if not m:
        return None
    try:
        dims = tuple(float(g) for g in m.groups())
    except ValueError:
        return None
    return dims if all(0.0 < d < 1e4 for d in dims) else None
