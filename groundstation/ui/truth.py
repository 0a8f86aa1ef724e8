"""Ground truth for the UI's top view, in simulation only: follows the CSV that
`blimp-sitl run --log FILE` writes (the format of blimpspec/truth.py: `pose,time_us,sysid,x,y,
z,roll,pitch,yaw,...`, world NED, origin at a floor corner) and keeps the newest pose of each
blimp. Display only: the control path never reads it (DESIGN.md). Reads are non-blocking and
tolerate a file that does not exist yet, grows, or is restarted.
"""

from __future__ import annotations

from pathlib import Path

from blimpspec.truth import TruthPose, parse_pose, parse_room

MAX_READ_BYTES = 1 << 20      # per poll; the newest poses are what matters


class TruthTail:
    """`poll()` reads what was appended since the last call; `poses` holds the newest, `room`
    the room's (length, width, height) [m] where the file gives it (None: not yet, or an old
    file without it)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.poses: dict[int, TruthPose] = {}
        self.room: tuple[float, float, float] | None = None
        self._offset = 0
        self._partial = ""

    def poll(self) -> dict[int, TruthPose]:
        try:
            size = self.path.stat().st_size
        except OSError:
            return self.poses
        if size < self._offset:            # a new simulator run rewrote the file
            self._offset, self._partial, self.poses, self.room = 0, "", {}, None
        if size - self._offset > MAX_READ_BYTES:
            self._offset, self._partial = size - MAX_READ_BYTES, ""
            skip_first = True
        else:
            skip_first = False
        try:
            with open(self.path, encoding="ascii", errors="replace") as f:
                f.seek(self._offset)
                chunk = f.read(size - self._offset)
        except OSError:
            return self.poses
        self._offset = size
        lines = (self._partial + chunk).split("\n")
        self._partial = lines.pop()            # an unfinished last line waits for the rest
        if skip_first and lines:
            lines.pop(0)
        for line in lines:
            if line.startswith("#"):
                self.room = parse_room(line) or self.room
                continue
            pose = parse_pose(line)
            if pose is not None:
                self.poses[pose.sysid] = pose
        return self.poses
