"""What happens in the swarm, as typed events with times and blimp ids: a switch requested,
done, cancelled or refused; a search started or ended; a blimp rebooted; an alert raised or
cleared. The swarm and the pipeline emit them into one EventStream; the UI's event log, the
experiment's swarm log and the tests consume them. The text of a log line is only an event's
rendering (`render()`): nothing parses it back.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar


@dataclass(frozen=True)
class SwarmEvent:
    t_s: float
    # the UI's event kind ("switch", "role", "alert", "alert-cleared"); None: not shown there
    ui_kind: ClassVar[str | None] = None
    # part of the swarm's log (Swarm.log_lines, the experiment's swarm_log)
    in_log: ClassVar[bool] = True

    @property
    def sysid(self) -> int:
        """The blimp the event is about (0: the swarm as a whole)."""
        return 0

    def text(self) -> str:
        raise NotImplementedError

    def render(self) -> str:
        """The event as one log line: its time, then its text."""
        return f"{self.t_s:.2f} {self.text()}"


@dataclass(frozen=True)
class SwitchRequested(SwarmEvent):
    new_leader: int
    source: str                      # "operator", "assistant", a script's name
    ui_kind: ClassVar[str | None] = "switch"

    def text(self) -> str:
        return f"switch to {self.new_leader} asked ({self.source})"


@dataclass(frozen=True)
class SwitchCancelled(SwarmEvent):
    new_leader: int                  # the switch that was pending
    ui_kind: ClassVar[str | None] = "switch"

    def text(self) -> str:
        return f"switch to {self.new_leader} cancelled"


@dataclass(frozen=True)
class SwitchRefused(SwarmEvent):
    new_leader: int
    reason: str
    in_log: ClassVar[bool] = False   # the SWITCH_REFUSED alert tells the operator

    def text(self) -> str:
        return f"switch to {self.new_leader} refused: {self.reason}"


@dataclass(frozen=True)
class Switched(SwarmEvent):
    old_leader: int
    new_leader: int
    epoch: int
    reason: str = ""                 # why beyond a switch (e.g. "blimp 1 rebooted")
    ui_kind: ClassVar[str | None] = "switch"

    @property
    def sysid(self) -> int:
        return self.new_leader

    def text(self) -> str:
        why = f": {self.reason}" if self.reason else ""
        return f"leader {self.old_leader} -> {self.new_leader} (epoch {self.epoch}){why}"


@dataclass(frozen=True)
class BlimpEvent(SwarmEvent):
    """An event about one blimp."""
    blimp: int

    @property
    def sysid(self) -> int:
        return self.blimp


@dataclass(frozen=True)
class SearchStarted(BlimpEvent):
    target: int
    ui_kind: ClassVar[str | None] = "role"

    def text(self) -> str:
        return f"blimp {self.blimp} lost blimp {self.target}: searching"


@dataclass(frozen=True)
class SearchEnded(BlimpEvent):
    target: int
    ui_kind: ClassVar[str | None] = "role"

    def text(self) -> str:
        return f"blimp {self.blimp} sees blimp {self.target}: following"


@dataclass(frozen=True)
class Retargeted(BlimpEvent):
    """The follow tree was re-planned (formation.follow_tree): the blimp follows another blimp
    now, one it holds a valid track of."""
    was_following: int
    target: int
    ui_kind: ClassVar[str | None] = "role"

    def text(self) -> str:
        return (f"blimp {self.blimp} follows blimp {self.target} now (follow tree; was "
                f"following blimp {self.was_following})")


@dataclass(frozen=True)
class Regrouped(BlimpEvent):
    """A blimp that followed another follower after a switch follows the leader now: it holds
    a valid track of it (swarm.Swarm keep_tracks)."""
    was_following: int
    target: int
    ui_kind: ClassVar[str | None] = "role"

    def text(self) -> str:
        return (f"blimp {self.blimp} sees the leader, blimp {self.target}: following it "
                f"(was following blimp {self.was_following})")


@dataclass(frozen=True)
class Rebooted(BlimpEvent):
    searching_for: int               # 0: it leads (a swarm of one)
    ui_kind: ClassVar[str | None] = "role"

    def text(self) -> str:
        if self.searching_for:
            return f"blimp {self.blimp} rebooted: searching for blimp {self.searching_for}"
        return f"blimp {self.blimp} rebooted"


@dataclass(frozen=True)
class AlertRaised(BlimpEvent):
    kind: Any                        # swarm.AlertKind
    message: str
    ui_kind: ClassVar[str | None] = "alert"
    in_log: ClassVar[bool] = False

    def text(self) -> str:
        return self.message


@dataclass(frozen=True)
class AlertCleared(BlimpEvent):
    kind: Any
    message: str                     # the alert's last text
    ui_kind: ClassVar[str | None] = "alert-cleared"
    in_log: ClassVar[bool] = False

    def text(self) -> str:
        return f"cleared: {self.message}"


class EventStream:
    """Events in the order they happened, each numbered from 1; the newest `limit` are kept.
    A consumer remembers the last number it took and asks for those after it."""

    def __init__(self, limit: int = 100_000):
        self._items: deque[tuple[int, SwarmEvent]] = deque(maxlen=limit)
        self.count = 0

    def emit(self, event: SwarmEvent) -> None:
        self.count += 1
        self._items.append((self.count, event))

    def since(self, number: int) -> list[tuple[int, SwarmEvent]]:
        """(number, event) of every kept event numbered above `number`."""
        if number >= self.count:
            return []
        return [item for item in self._items if item[0] > number]

    def __iter__(self):
        return (event for _, event in self._items)

    def __len__(self) -> int:
        return len(self._items)
