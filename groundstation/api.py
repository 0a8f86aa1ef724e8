"""The typed interface between the operator UI and the ground station: what the UI reads
(`StationView`, which app.GroundStation satisfies), the commands it gives (`OperatorInput`,
which pilot.ManualInput satisfies: every UI command goes through it, the same path as a
keyboard, and takes effect at the next control step), and the public message hook
(`StationView.subscribe`). The UI uses nothing else of the ground station.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol

from groundstation.app import LoopStats, Pipeline
from groundstation.config import SwarmConfig
from groundstation.link import Link


class OperatorInput(Protocol):
    """The operator's commands (the UI, a keyboard, a gamepad)."""
    deadman_s: float              # sticks older than this count as released

    def set_sticks(self, t_s: float, forward: float = 0.0, vertical: float = 0.0,
                   yaw: float = 0.0) -> None: ...

    def request_leader(self, sysid: int) -> None: ...

    def accept_proposal(self) -> None: ...

    def ignore_proposal(self) -> None: ...

    def cancel_switch(self) -> None: ...

    def arm(self, sysid: int, arm: bool, force: bool = False) -> None: ...

    def emergency_stop(self) -> None: ...


class Camera(Protocol):
    """A camera as the ground station reads it."""
    opened: bool                  # the source is open (a dead camera is retried)

    def latest(self) -> tuple[int, float, Any] | None: ...   # (seq, captured [s], BGR frame)


class StationView(Protocol):
    """What the UI may read of a running ground station."""
    cfg: SwarmConfig
    pipeline: Pipeline            # status, swarm, tracks, alerts, events, the assistant
    links: Mapping[int, Link]
    cameras: Mapping[int, Camera]
    operator: OperatorInput
    stats: LoopStats

    def now(self) -> float: ...

    def subscribe(self, msg_type: str, handler: Callable[[int, Any, float], None]) -> None: ...
