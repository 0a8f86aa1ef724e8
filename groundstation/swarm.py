"""Swarm roles and the paper's leader switch ("Leader Switch Algorithm", Fig. 5) as explicit
tables: the switch waits for mutual visibility of the current and new leader, else the leader-
selection error; the blimp not involved searches (rotates) until it sees the new leader. Also the
turn rule (next waypoint left -> i+1, right -> i+2), the lost-leader alert, the switch assistant
(beyond the paper) and the BLIMP_SWARM_ROLE content. Time is passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import mavlink_dialect
from groundstation.events import (
    AlertCleared,
    AlertRaised,
    EventStream,
    Rebooted,
    Regrouped,
    Retargeted,
    SearchEnded,
    SearchStarted,
    SwarmEvent,
    SwitchCancelled,
    Switched,
    SwitchRefused,
    SwitchRequested,
)

# BLIMP_ROLE of the dialect (IDLE, LEADER, FOLLOWER, SEARCHING)
Role = mavlink_dialect.int_enum("BLIMP_ROLE", "Role", __name__)


class Side(Enum):
    LEFT = "left"
    RIGHT = "right"


class AlertKind(Enum):
    LEADER_SELECTION = "leader_selection"   # the paper's Fig. 4 error
    LOST_LEADER = "lost_leader"             # a search ran past its timeout
    SWITCH_REFUSED = "switch_refused"       # a request naming no blimp of the swarm
    CAMERA_LOST = "camera_lost"             # no frame from a blimp's camera (it searches)
    CAMERA_FROZEN = "camera_frozen"         # the same image again and again (it searches)
    LINK_LOST = "link_lost"                 # no telemetry from a blimp
    INCOMPATIBLE = "incompatible"           # firmware built from another dialect: not flown
    REBOOTED = "rebooted"                   # restarted in flight: re-armed, rejoining
    CONTROLLER_ERROR = "controller_error"   # a blimp's setpoint step raised: it holds
    SWITCH_TIMED_OUT = "switch_timed_out"   # a pending switch waited past its timeout


@dataclass(frozen=True)
class Alert:
    kind: AlertKind
    sysid: int          # the blimp it is about
    text: str
    since_s: float


# "observer sees target": True when observer's camera has a recent detection of target.
Sees = Callable[[int, int], bool]
# "observer has a usable track of target" (bridged through short dropouts).
Tracks = Callable[[int, int], bool]


def turn_rule(order: tuple[int, ...], leader: int, side: Side) -> int:
    """The paper's rule at waypoint j: next waypoint to the left -> blimp i+1, to the right ->
    blimp i+2 (indices modulo the swarm order)."""
    i = order.index(leader)
    step = 1 if side is Side.LEFT else 2
    return order[(i + step) % len(order)]


def turn_choice(order: tuple[int, ...], leader: int, side: Side,
                follows: dict[int, int] | None = None,
                lateral_m: dict[int, float] | None = None) -> int:
    """The turn rule generalised: the new leader must see the leader (mutual visibility), so
    it is one of the leader's own followers (follows; all the others where none does); among
    them the one farthest to the turn side (lateral_m: each blimp's place to the leader's
    right [m], from the layout or what the operator sees), else the paper's i+1/i+2 where it
    is one of them, else the first of them in swarm order. For the paper's triangle (i+1 on
    the left, i+2 on the right, both following the leader) this is the paper's rule."""
    paper = turn_rule(order, leader, side)
    direct = [s for s in order if s != leader and follows and follows.get(s) == leader]
    if not direct:
        direct = [s for s in order if s != leader]
    if not direct:
        return paper
    if lateral_m is not None and all(s in lateral_m for s in direct):
        sign = 1.0 if side is Side.RIGHT else -1.0
        return max(direct, key=lambda s: (sign * lateral_m[s], s == paper))
    return paper if paper in direct else direct[0]


def lateral_of(heading_rad: float, from_ne: tuple[float, float],
               to_ne: tuple[float, float]) -> float:
    """How far [m] a point lies to the right of a heading (NED yaw, positive clockwise from
    north) through from_ne."""
    dn, de = to_ne[0] - from_ne[0], to_ne[1] - from_ne[1]
    return math.cos(heading_rad) * de - math.sin(heading_rad) * dn


def side_of(heading_rad: float, from_ne: tuple[float, float], to_ne: tuple[float, float]) -> Side:
    """Which side of a heading (NED yaw, positive clockwise from north) a point lies on."""
    return Side.RIGHT if lateral_of(heading_rad, from_ne, to_ne) > 0 else Side.LEFT


class Phase(Enum):
    STEADY = "steady"       # one leader, no switch asked for
    PENDING = "pending"     # a new leader was asked for; waiting for mutual visibility


class Event(Enum):
    REQUEST = "request"
    CANCEL = "cancel"
    TICK = "tick"


@dataclass
class SwarmState:
    order: tuple[int, ...]
    leader: int
    roles: dict[int, Role]
    follows: dict[int, int]                 # whom each blimp follows / searches for (0: none)
    phase: Phase = Phase.STEADY
    pending: int = 0                        # requested new leader while PENDING
    pending_source: str = ""
    pending_since_s: float = 0.0            # when the pending switch was asked for
    epoch: int = 0
    switch_timeout_s: float = math.inf      # a pending switch is given up after this long
    now_s: float = 0.0                      # the time of the call being handled (events)
    search_since_s: dict[int, float] = field(default_factory=dict)
    alerts: dict[tuple[AlertKind, int], Alert] = field(default_factory=dict)
    planned: set[int] = field(default_factory=set)   # re-targeted by the follow tree (retarget)


# -- the leader-switch table: (phase, event, guard, action, next phase); first match wins ------

def _g_always(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return True


def _g_unknown(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return new not in s.order


def _g_is_leader(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return new == s.leader


def _g_mutual(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return sees(s.leader, s.pending) and sees(s.pending, s.leader)


def _g_timed_out(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return s.now_s - s.pending_since_s >= s.switch_timeout_s


def _g_leader_blind(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return not sees(s.leader, s.pending)


def _g_new_blind(s: SwarmState, new: int, sees: Sees | None) -> bool:
    return not sees(s.pending, s.leader)


SWITCH_TABLE = [
    # a request naming no blimp of the swarm is refused, whatever the phase
    (None, Event.REQUEST, _g_unknown, "refuse", None),
    # asking for the blimp that already leads: nothing to do (and it cancels a pending switch)
    (Phase.STEADY, Event.REQUEST, _g_is_leader, "nothing", Phase.STEADY),
    (Phase.PENDING, Event.REQUEST, _g_is_leader, "cancel", Phase.STEADY),
    # a new leader asked for: wait for mutual visibility (a later request replaces it)
    (Phase.STEADY, Event.REQUEST, _g_always, "set_pending", Phase.PENDING),
    (Phase.PENDING, Event.REQUEST, _g_always, "set_pending", Phase.PENDING),
    (Phase.PENDING, Event.CANCEL, _g_always, "cancel", Phase.STEADY),
    (Phase.STEADY, Event.CANCEL, _g_always, "nothing", Phase.STEADY),
    # each tick: switch on mutual visibility, else give up past the timeout (the old leader
    # keeps the lead), else tell the operator what blocks it
    (Phase.PENDING, Event.TICK, _g_mutual, "switch", Phase.STEADY),
    (Phase.PENDING, Event.TICK, _g_timed_out, "time_out", Phase.STEADY),
    (Phase.PENDING, Event.TICK, _g_leader_blind, "error_leader_blind", Phase.PENDING),
    (Phase.PENDING, Event.TICK, _g_new_blind, "error_new_blind", Phase.PENDING),
    (Phase.STEADY, Event.TICK, _g_always, "nothing", Phase.STEADY),
]


# -- the per-blimp role table for blimps that are not the leader: (role, guard, next role) -------
# guard inputs: has_track (a usable, bridged track of its target), sees (a recent detection)

FOLLOW_TABLE = [
    # following and the track holds (a short dropout is bridged by the Kalman filter)
    (Role.FOLLOWER, lambda track, seen: track, Role.FOLLOWER),
    # following but the track is gone: search for the target
    (Role.FOLLOWER, lambda track, seen: not track, Role.SEARCHING),
    # searching and the target is in view again: follow it at once
    (Role.SEARCHING, lambda track, seen: seen, Role.FOLLOWER),
    # searching and still nothing: keep rotating (the timeout raises an alert, not a role)
    (Role.SEARCHING, lambda track, seen: not seen, Role.SEARCHING),
]


def follow_next(role: Role, has_track: bool, seen: bool) -> Role:
    """The FOLLOW_TABLE row that matches (the table is complete)."""
    return next(nxt for row_role, guard, nxt in FOLLOW_TABLE
                if row_role is role and guard(has_track, seen))


class Swarm:
    """Roles, the leader switch and the searches of one swarm. What happens is emitted as typed
    events (groundstation/events.py) into `events` (its own stream unless one is given)."""

    def __init__(self, order: tuple[int, ...], leader: int, search_timeout_s: float = 20.0,
                 events: EventStream | None = None, switch_timeout_s: float = math.inf,
                 keep_tracks: bool = False):
        """switch_timeout_s: a pending switch is given up after this long (the old leader
        keeps the lead, SWITCH_TIMED_OUT alert). keep_tracks: at a switch, a blimp holding a
        valid track of whom it follows keeps following it (the old leader's followers follow
        the old leader, which follows the new one) instead of searching for the new leader; a
        follower of another follower re-joins the leader as soon as it holds a valid track of
        it (docs/groundstation.md "The handover")."""
        if leader not in order:
            raise ValueError(f"leader {leader} is not in the swarm {order}")
        self.search_timeout_s = search_timeout_s
        self.keep_tracks = keep_tracks
        self.events = events if events is not None else EventStream()
        self._tracks: Tracks | None = None  # the tick's tracks (for its switch action)
        roles = {s: (Role.LEADER if s == leader else Role.SEARCHING) for s in order}
        follows = {s: (0 if s == leader else leader) for s in order}
        self.s = SwarmState(order, leader, roles, follows, switch_timeout_s=switch_timeout_s)
        for sysid in order:
            if sysid != leader:
                self.s.search_since_s[sysid] = 0.0

    # -- queries ---------------------------------------------------------------------------------

    @property
    def leader(self) -> int:
        return self.s.leader

    def role(self, sysid: int) -> Role:
        return self.s.roles[sysid]

    def follows(self, sysid: int) -> int:
        return self.s.follows[sysid]

    @property
    def following(self) -> dict[int, int]:
        """Whom each blimp follows or searches for (0: none), by system id (a copy)."""
        return dict(self.s.follows)

    def regroups(self, sysid: int) -> bool:
        """sysid follows a blimp that does not lead, kept on it through a handover (not the
        follow tree's plan): it re-joins the leader by itself once it can (tick's joins)."""
        target = self.s.follows[sysid]
        return (sysid != self.s.leader and target not in (0, self.s.leader)
                and sysid not in self.s.planned)

    @property
    def pending(self) -> int:
        return self.s.pending if self.s.phase is Phase.PENDING else 0

    def alerts(self) -> list[Alert]:
        return list(self.s.alerts.values())

    def search_since(self, sysid: int) -> float | None:
        """When blimp sysid's search began (None unless it searches)."""
        return self.s.search_since_s.get(sysid) if self.s.roles[sysid] is Role.SEARCHING \
            else None

    def log_lines(self) -> list[str]:
        """The swarm's log: switches, searches and reboots, each rendered as one line."""
        return [e.render() for e in self.events if e.in_log]

    def _emit(self, event: SwarmEvent) -> None:
        self.events.emit(event)

    # -- events ----------------------------------------------------------------------------------

    def request_switch(self, new_leader: int, t_s: float, source: str = "operator") -> str:
        """The operator (or the turn rule, or an accepted assistant proposal) asks for a new
        leader. Returns the action taken."""
        self.s.now_s = t_s
        self.s.pending_source = source
        return self._dispatch(Event.REQUEST, t_s, new_leader, None)

    def cancel_switch(self, t_s: float) -> str:
        self.s.now_s = t_s
        return self._dispatch(Event.CANCEL, t_s, 0, None)

    def rejoin(self, sysid: int, t_s: float, tracks: Tracks | None = None) -> int:
        """A blimp restarted (rebooted in flight): it comes back as a follower that searches
        for whom it follows, and the REBOOTED alert stands until it sees it. When it led, the
        lead passes at once, since a switch cannot wait for the mutual visibility of a leader
        that is not flying: to the next blimp in the swarm order with a valid track of it (it
        flies in formation), else the next one; the others search for the new leader, as after
        a switch. A pending switch to or from it is cancelled. Returns the leader now."""
        if sysid not in self.s.order:
            raise ValueError(f"blimp {sysid} is not in the swarm {self.s.order}")
        self.s.now_s = t_s
        old, order = self.s.leader, self.s.order
        if self.s.phase is Phase.PENDING and (sysid == old or self.s.pending == sysid):
            self._a_cancel(t_s, 0)
            self.s.phase = Phase.STEADY
        if sysid == old and len(order) > 1:
            i = order.index(sysid)
            after = [order[(i + k) % len(order)] for k in range(1, len(order))]
            new = next((c for c in after if tracks is not None and tracks(c, sysid)), after[0])
            self._hand_over(t_s, new, old_follows=False, why=f"blimp {old} rebooted",
                            tracks=tracks)
            text = (f"blimp {sysid} rebooted in flight: blimp {new} leads now; blimp {sysid} "
                    f"rejoins as a follower")
        elif sysid != old:
            self.s.roles[sysid] = Role.SEARCHING
            self.s.search_since_s[sysid] = t_s
            self._clear(AlertKind.LOST_LEADER, sysid)
            text = f"blimp {sysid} rebooted in flight: rejoining as a follower"
        else:
            text = f"blimp {sysid} rebooted"
        self._raise(AlertKind.REBOOTED, sysid, text, t_s)
        self._emit(Rebooted(t_s, sysid, self.s.follows[sysid] if sysid != self.s.leader else 0))
        return self.s.leader

    def retarget(self, sysid: int, target: int, t_s: float) -> None:
        """The follow tree was re-planned: non-leader sysid follows target now (the planner's
        tree is rooted at the leader, so no cycle). Its role follows at the next tick; a blimp
        planned to follow a follower does not re-join the leader by itself (tick's joins) until
        the lead passes on."""
        if sysid == self.s.leader or target == sysid or target not in self.s.order:
            raise ValueError(f"blimp {sysid} cannot follow blimp {target}")
        was = self.s.follows[sysid]
        if target == self.s.leader:
            self.s.planned.discard(sysid)
        else:
            self.s.planned.add(sysid)
        if was != target:
            self.s.follows[sysid] = target
            self._emit(Retargeted(t_s, sysid, was, target))

    def tick(self, t_s: float, sees: Sees, tracks: Tracks | None = None,
             joins: Tracks | None = None) -> str:
        """Advance the switch (mutual visibility, timeout) and every non-leader's role. joins:
        "observer may follow target now" for a follower of a follower that sees the leader
        (its track valid at a range it can follow from; tracks where not given)."""
        self.s.now_s = t_s
        tracks = self._tracks = tracks or sees
        action = self._dispatch(Event.TICK, t_s, 0, sees)
        self._update_followers(t_s, sees, tracks, joins or tracks)
        return action

    def _dispatch(self, event: Event, t_s: float, new: int, sees: Sees | None) -> str:
        for phase, ev, guard, action, nxt in SWITCH_TABLE:
            if ev is event and (phase is None or phase is self.s.phase) and guard(self.s, new,
                                                                                    sees):
                getattr(self, "_a_" + action)(t_s, new)
                if nxt is not None:
                    self.s.phase = nxt
                return action
        raise AssertionError(f"no row for {self.s.phase} / {event}")  # the table is complete

    # -- actions ---------------------------------------------------------------------------------

    def _a_nothing(self, t_s: float, new: int) -> None:
        pass

    def _a_refuse(self, t_s: float, new: int) -> None:
        self._emit(SwitchRefused(t_s, new, f"blimp {new} is not in the swarm"))
        self._raise(AlertKind.SWITCH_REFUSED, new, f"blimp {new} is not in the swarm", t_s)

    def _a_set_pending(self, t_s: float, new: int) -> None:
        self._clear(AlertKind.SWITCH_REFUSED)
        self._clear(AlertKind.SWITCH_TIMED_OUT)
        if self.s.pending != new or self.s.phase is not Phase.PENDING:
            self.s.pending_since_s = t_s     # a repeated request does not restart the clock
        if self.s.pending != new:
            self._clear(AlertKind.LEADER_SELECTION)
        self.s.pending = new
        self._emit(SwitchRequested(t_s, new, self.s.pending_source))

    def _a_cancel(self, t_s: float, new: int) -> None:
        self._emit(SwitchCancelled(t_s, self.s.pending))
        self.s.pending = 0
        self._clear(AlertKind.LEADER_SELECTION)

    def _a_time_out(self, t_s: float, new: int) -> None:
        old, target = self.s.leader, self.s.pending
        waited = t_s - self.s.pending_since_s
        self._a_cancel(t_s, new)
        self._raise(AlertKind.SWITCH_TIMED_OUT, target,
                    f"switch to blimp {target} given up after {waited:.0f} s without mutual "
                    f"visibility: blimp {old} keeps the lead", t_s)

    def _a_error_leader_blind(self, t_s: float, new: int) -> None:
        old, target = self.s.leader, self.s.pending
        self._raise(AlertKind.LEADER_SELECTION, old,
                    f"blimp {old} cannot see blimp {target}: yaw the leader to bring it into "
                    f"view", t_s)

    def _a_error_new_blind(self, t_s: float, new: int) -> None:
        old, target = self.s.leader, self.s.pending
        self._raise(AlertKind.LEADER_SELECTION, target,
                    f"blimp {target} cannot see blimp {old}: wait until it finds the leader, or "
                    f"choose another", t_s)

    def _a_switch(self, t_s: float, new: int) -> None:
        new, self.s.pending = self.s.pending, 0
        self._hand_over(t_s, new, old_follows=True, tracks=self._tracks)

    def _hand_over(self, t_s: float, new: int, old_follows: bool, why: str = "",
                   tracks: Tracks | None = None) -> None:
        """The lead passes to `new` (a new epoch). The old leader follows it at once when
        old_follows (after a switch it sees it: mutual visibility), else searches for it; every
        other blimp searches for it (the follow table turns a search that already sees the new
        leader into following at the next tick), except with keep_tracks one that holds a
        valid track of whom it follows (not the new leader, nor an old leader that does not
        follow): it keeps following it, a tree of depth 2, undone by _update_followers."""
        old = self.s.leader
        self.s.leader = new
        self.s.epoch = (self.s.epoch + 1) & 0xFFFF
        self.s.planned.clear()
        self._clear(AlertKind.LEADER_SELECTION)
        for sysid in self.s.order:
            target = self.s.follows[sysid]
            if sysid == new:
                self.s.roles[sysid], self.s.follows[sysid] = Role.LEADER, 0
                self.s.search_since_s.pop(sysid, None)
                self._clear(AlertKind.LOST_LEADER, sysid)
            elif sysid == old and old_follows:
                self.s.roles[sysid], self.s.follows[sysid] = Role.FOLLOWER, new
            elif (self.keep_tracks and tracks is not None and target not in (0, new)
                  and (target != old or old_follows)
                  and self.s.roles[sysid] is Role.FOLLOWER and tracks(sysid, target)):
                pass                                # keeps following: no search
            else:
                self.s.roles[sysid], self.s.follows[sysid] = Role.SEARCHING, new
                self.s.search_since_s[sysid] = t_s
                self._clear(AlertKind.LOST_LEADER, sysid)
        self._emit(Switched(t_s, old, new, self.s.epoch, why))

    def _update_followers(self, t_s: float, sees: Sees, tracks: Tracks, joins: Tracks) -> None:
        leader = self.s.leader
        for sysid in self.s.order:
            role = self.s.roles[sysid]
            if role not in (Role.FOLLOWER, Role.SEARCHING):
                continue
            target = self.s.follows[sysid]
            if self.regroups(sysid) and joins(sysid, leader):
                # it follows a follower and holds a valid track of the leader: it re-joins the
                # leader (never a cycle: the leader follows nobody)
                self.s.follows[sysid] = leader
                self._emit(Regrouped(t_s, sysid, target, leader))
                target = leader
            has_track, seen = tracks(sysid, target), sees(sysid, target)
            nxt = follow_next(role, has_track, seen)
            if nxt is Role.SEARCHING and role is Role.FOLLOWER:
                self.s.search_since_s[sysid] = t_s
                self._emit(SearchStarted(t_s, sysid, target))
            elif nxt is Role.FOLLOWER and role is Role.SEARCHING:
                self.s.search_since_s.pop(sysid, None)
                self._clear(AlertKind.LOST_LEADER, sysid)
                self._clear(AlertKind.REBOOTED, sysid)
                self._emit(SearchEnded(t_s, sysid, target))
            self.s.roles[sysid] = nxt
            if nxt is Role.SEARCHING:
                since = self.s.search_since_s.setdefault(sysid, t_s)
                if t_s - since >= self.search_timeout_s:
                    self._raise(AlertKind.LOST_LEADER, sysid,
                                f"blimp {sysid} lost its leader (blimp {target}): searching for "
                                f"{t_s - since:.0f} s", since + self.search_timeout_s)

    # -- alerts ----------------------------------------------------------------------------------

    def _raise(self, kind: AlertKind, sysid: int, text: str, t_s: float) -> None:
        key = (kind, sysid) if kind is not AlertKind.LEADER_SELECTION else (kind, 0)
        old = self.s.alerts.get(key)
        if old is not None and old.sysid != sysid:      # the selection error changed blimp
            self._emit(AlertCleared(t_s, old.sysid, old.kind, old.text))
        if old is None or old.sysid != sysid:
            self._emit(AlertRaised(t_s, sysid, kind, text))
        self.s.alerts[key] = Alert(kind, sysid, text, old.since_s if old and old.sysid == sysid
                                   else t_s)

    def _clear(self, kind: AlertKind, sysid: int | None = None) -> None:
        for key in list(self.s.alerts):
            if key[0] is kind and (sysid is None or self.s.alerts[key].sysid == sysid):
                gone = self.s.alerts.pop(key)
                self._emit(AlertCleared(self.s.now_s, gone.sysid, gone.kind, gone.text))

    # -- BLIMP_SWARM_ROLE --------------------------------------------------------------------------

    def role_message(self, time_ms: int) -> dict:
        """Keyword arguments of the dialect's blimp_swarm_role_encode."""
        order = self.s.order[:16]
        pad = [0] * (16 - len(order))
        return dict(time_ms=time_ms & 0xFFFFFFFF, epoch=self.s.epoch,
                    leader_sysid=self.s.leader, count=len(order),
                    sysid=list(order) + pad,
                    role=[int(self.s.roles[s]) for s in order] + pad,
                    follows=[self.s.follows[s] for s in order] + pad,
                    pending_leader_sysid=self.pending)


@dataclass(frozen=True)
class Proposal:
    new_leader: int
    side: Side
    since_s: float
    text: str


class SwitchAssistant:
    """Beyond the paper: proposes the turn-rule switch when the operator's commanded turn
    becomes sharp (|yaw command| above a fraction of full scale, or the leader's measured yaw
    rate above a rate, held for hold_s). The UI accepts (-> request_switch) or ignores it
    (quiet for cooldown_s)."""

    def __init__(self, turn_rate_rad_s: float = 0.35, command_fraction: float = 0.6,
                 hold_s: float = 1.0, cooldown_s: float = 10.0):
        self.turn_rate_rad_s = turn_rate_rad_s
        self.command_fraction = command_fraction
        self.hold_s = hold_s
        self.cooldown_s = cooldown_s
        self.sharp_since: float | None = None
        self.sharp_sign = 0.0
        self.quiet_until = -math.inf
        self.proposal: Proposal | None = None

    def update(self, t_s: float, order: tuple[int, ...], leader: int, yaw_command_fraction: float,
               leader_yaw_rate_rad_s: float | None = None,
               follows: dict[int, int] | None = None,
               lateral_m: dict[int, float] | None = None) -> Proposal | None:
        """follows and lateral_m (each blimp's place to the leader's right, from the swarm
        layout) make the proposal turn_choice's: the leader's own follower farthest to the
        turn side; without them the paper's turn rule."""
        rate = leader_yaw_rate_rad_s if leader_yaw_rate_rad_s is not None else 0.0
        sharp_cmd = abs(yaw_command_fraction) >= self.command_fraction
        sharp_rate = abs(rate) >= self.turn_rate_rad_s
        sign = math.copysign(1.0, yaw_command_fraction if sharp_cmd else rate)
        if not (sharp_cmd or sharp_rate):
            self.sharp_since, self.proposal = None, None
            return None
        if self.sharp_since is None or sign != self.sharp_sign:
            self.sharp_since, self.sharp_sign = t_s, sign
        if self.proposal is not None and self.proposal.new_leader == leader:
            self.proposal = None  # it was accepted: that blimp leads now
        if (self.proposal is None and t_s - self.sharp_since >= self.hold_s
                and t_s >= self.quiet_until and len(order) > 1):
            side = Side.RIGHT if sign > 0 else Side.LEFT
            new = turn_choice(order, leader, side, follows, lateral_m)
            self.proposal = Proposal(new, side, t_s,
                                     f"sharp {side.value} turn: hand the lead to blimp {new}?")
        return self.proposal

    def ignore(self, t_s: float) -> None:
        self.proposal = None
        self.quiet_until = t_s + self.cooldown_s

    def accept(self, t_s: float) -> Proposal | None:
        """The operator takes the proposal: the caller requests the switch it names."""
        proposal, self.proposal = self.proposal, None
        self.quiet_until = t_s + self.cooldown_s
        return proposal
