"""Operator input as one interface (issue 5, "Operator input"): each source turns what the
operator sees into a stick command for the leader (forward, vertical, yaw in [-1, 1]) plus leader
requests. Sources: `ManualInput`, the plain command object the web UI feeds (keyboard, gamepad;
dead-man timeout), and `ScriptedPilot`, which flies the leader through waypoints like a person:
a reaction delay, bounded stick rates, and the paper's turn rule at the chosen waypoints.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

from groundstation.control import Setpoint, SetpointMode
from groundstation.swarm import Alert, AlertKind, Side, lateral_of, side_of, turn_choice


@dataclass(frozen=True)
class OperatorCommand:
    """Sticks in [-1, 1]: forward (positive ahead), vertical (positive up), yaw (positive
    right, nose right)."""
    forward: float = 0.0
    vertical: float = 0.0
    yaw: float = 0.0


@dataclass(frozen=True)
class StickScale:
    """Full-scale stick -> BLIMP_SETPOINT OPERATOR fields (body FRD: force_z < 0 climbs)."""
    force_x_max_n: float = 0.12
    force_z_max_n: float = 0.15
    torque_z_max_nm: float = 0.012


def operator_setpoint(cmd: OperatorCommand, sysid: int, scale: StickScale) -> Setpoint:
    clamp = lambda v: max(-1.0, min(1.0, v)) if math.isfinite(v) else 0.0  # noqa: E731
    return Setpoint(sysid, SetpointMode.OPERATOR,
                    force_x_n=clamp(cmd.forward) * scale.force_x_max_n,
                    force_z_n=-clamp(cmd.vertical) * scale.force_z_max_n,
                    torque_z_nm=clamp(cmd.yaw) * scale.torque_z_max_nm)


@dataclass(frozen=True)
class Pose:
    """A blimp as the operator sees it in the room (in simulation: the ground truth)."""
    north_m: float
    east_m: float
    height_m: float
    yaw_rad: float
    yaw_rate_rad_s: float = 0.0
    climb_rate_m_s: float = 0.0


@dataclass(frozen=True)
class OperatorView:
    t_s: float
    order: tuple[int, ...]
    leader: int
    poses: dict[int, Pose] = field(default_factory=dict)
    alerts: tuple[Alert, ...] = ()
    pending: int = 0
    follows: dict[int, int] = field(default_factory=dict)   # whom each blimp follows (0: none)
    auto_handover: bool = False      # the ground station turns the old leader at a switch
    handover_turning: bool = False   # ... and placed the new leader to do it at the last step


@dataclass(frozen=True)
class OperatorOutput:
    """What the operator asked for at one control step: the leader's sticks, and one-shot
    requests (the swarm's: a new leader, cancel a pending switch, accept or ignore the switch
    assistant's proposal; the links': arm/disarm, the emergency stop)."""
    command: OperatorCommand
    leader_request: int = 0       # a blimp to make leader, 0 for none
    accept_proposal: bool = False
    cancel_switch: bool = False
    ignore_proposal: bool = False
    arm: tuple[tuple[int, bool, bool], ...] = ()   # (sysid or 0 for all, arm, force)
    estop: bool = False           # disarm every blimp at once (and again), sticks to zero


class OperatorSource(Protocol):
    def poll(self, view: OperatorView) -> OperatorOutput: ...


class ManualInput:
    """What a person feeds, through the web UI or a keyboard: the latest sticks (dead-man: zero
    once they are older than deadman_s, e.g. keys released or page hidden) and one-shot
    requests, taken at the next control step."""

    def __init__(self, deadman_s: float = 0.5):
        self.deadman_s = deadman_s
        self._command = OperatorCommand()
        self._stamp_s = -math.inf
        self._request = 0
        self._accept = False
        self._cancel = False
        self._ignore = False
        self._arm: list[tuple[int, bool, bool]] = []
        self._estop = False

    def set_sticks(self, t_s: float, forward: float = 0.0, vertical: float = 0.0,
                   yaw: float = 0.0) -> None:
        self._command = OperatorCommand(forward, vertical, yaw)
        self._stamp_s = t_s

    def request_leader(self, sysid: int) -> None:
        self._request = sysid

    def accept_proposal(self) -> None:
        self._accept = True

    def ignore_proposal(self) -> None:
        self._ignore = True

    def cancel_switch(self) -> None:
        self._cancel = True

    def arm(self, sysid: int, arm: bool, force: bool = False) -> None:
        """Arm or disarm one blimp (sysid 0: every blimp); `force` disarms even in flight."""
        self._arm.append((sysid, arm, force))

    def emergency_stop(self) -> None:
        """Disarm every blimp now; the sticks go to zero."""
        self._estop = True
        self._command, self._stamp_s = OperatorCommand(), -math.inf

    def poll(self, view: OperatorView) -> OperatorOutput:
        live = view.t_s - self._stamp_s <= self.deadman_s
        out = OperatorOutput(self._command if live else OperatorCommand(), self._request,
                             self._accept, self._cancel, self._ignore, tuple(self._arm),
                             self._estop)
        self._request, self._accept, self._cancel, self._ignore = 0, False, False, False
        self._arm, self._estop = [], False
        return out


@dataclass(frozen=True)
class PilotParams:
    reaction_delay_s: float = 0.4
    stick_rate_per_s: float = 2.0       # a stick moves at most this much full scale per second
    cruise: float = 0.6                 # forward stick on a straight leg
    yaw_gain_per_rad: float = 1.2
    yaw_rate_damping_s: float = 1.5
    yaw_deadband_rad: float = 0.05
    slow_heading_error_rad: float = 0.8  # no forward stick beyond this heading error
    arrive_radius_m: float = 0.6
    # no forward or yaw stick before this session time (the followers form up meanwhile)
    start_hold_s: float = 0.0
    height_m: float = 1.2
    height_gain_per_m: float = 2.0
    climb_damping_s: float = 1.5


class ScriptedPilot:
    """A simulated person flying the leader: looks at the room with a reaction delay, steers
    toward the next waypoint, and at the waypoints in `switch_at` applies the turn rule (next
    waypoint left -> blimp i+1, right -> i+2). While the leader-selection error stands, it yaws
    the leader toward the new leader until the switch happens."""

    def __init__(self, waypoints_ne: list[tuple[float, float]], switch_at: tuple[int, ...] = (),
                 params: PilotParams | None = None):
        self.waypoints = list(waypoints_ne)
        self.switch_at = set(switch_at)
        self.p = params or PilotParams()
        self.next_wp = 0
        self._seen: deque[OperatorView] = deque()
        self._sticks = OperatorCommand()
        self._last_t: float | None = None
        self.requests: list[tuple[float, int, Side]] = []
        self._asked_s = -math.inf      # the view time of its last switch request
        self.done = False

    def _delayed(self, view: OperatorView) -> OperatorView | None:
        self._seen.append(view)
        ready = None
        while self._seen and self._seen[0].t_s <= view.t_s - self.p.reaction_delay_s:
            ready = self._seen.popleft()
        if ready is not None:
            self._seen.appendleft(ready)  # keep the newest ready view for the next poll
        return ready

    def _slew(self, target: OperatorCommand, dt: float) -> OperatorCommand:
        step = self.p.stick_rate_per_s * dt

        def move(now: float, goal: float) -> float:
            goal = max(-1.0, min(1.0, goal))
            return now + max(-step, min(step, goal - now))

        s = self._sticks
        return OperatorCommand(move(s.forward, target.forward), move(s.vertical, target.vertical),
                               move(s.yaw, target.yaw))

    def poll(self, view: OperatorView) -> OperatorOutput:
        dt = 0.0 if self._last_t is None else max(view.t_s - self._last_t, 0.0)
        self._last_t = view.t_s
        seen = self._delayed(view)
        request = 0
        target = OperatorCommand()
        if seen is not None and seen.leader in seen.poses:
            target, request = self._decide(seen)
            if seen.t_s < self.p.start_hold_s:
                target = OperatorCommand(0.0, target.vertical, 0.0)
        self._sticks = self._slew(target, dt)
        return OperatorOutput(self._sticks, request)

    def _decide(self, v: OperatorView) -> tuple[OperatorCommand, int]:
        me = v.poses[v.leader]
        vertical = (self.p.height_gain_per_m * (self.p.height_m - me.height_m)
                    - self.p.climb_damping_s * me.climb_rate_m_s)
        request = 0
        if self.next_wp < len(self.waypoints):
            wp = self.waypoints[self.next_wp]
            if math.hypot(wp[0] - me.north_m, wp[1] - me.east_m) < self.p.arrive_radius_m:
                if self.next_wp in self.switch_at and self.next_wp + 1 < len(self.waypoints):
                    side = side_of(me.yaw_rad, (me.north_m, me.east_m),
                                   self.waypoints[self.next_wp + 1])
                    request = turn_choice(v.order, v.leader, side, v.follows,
                                          _lateral(me, v.poses))
                    self.requests.append((v.t_s, request, side))
                    self._asked_s = v.t_s
                self.next_wp += 1
        if self.next_wp >= len(self.waypoints):
            self.done = True
            return OperatorCommand(0.0, vertical, self._yaw_toward(me, None)), request
        blind = any(a.kind is AlertKind.LEADER_SELECTION and a.sysid == v.leader
                    for a in v.alerts)
        # the ground station turns the old leader (the automatic handover): hands off the yaw
        # and forward sticks while the switch is pending, and while its own request is still
        # on its way (the views of the reaction delay predate it)
        asked = request or v.t_s <= self._asked_s + self.p.reaction_delay_s
        if v.auto_handover and (asked or v.pending) and not (blind and not v.handover_turning):
            return OperatorCommand(0.0, vertical, 0.0), request
        if blind and v.pending in v.poses:
            other = v.poses[v.pending]
            # the paper: the operator rotates the leader until it sees the new leader
            return OperatorCommand(0.0, vertical,
                                   self._yaw_toward(me, (other.north_m, other.east_m))), request
        wp = self.waypoints[self.next_wp]
        error = _heading_error(me, wp)
        forward = self.p.cruise * max(0.0, 1.0 - abs(error) / self.p.slow_heading_error_rad)
        return OperatorCommand(forward, vertical, self._yaw_toward(me, wp)), request

    def _yaw_toward(self, me: Pose, point: tuple[float, float] | None) -> float:
        error = 0.0 if point is None else _heading_error(me, point)
        if abs(error) < self.p.yaw_deadband_rad:
            error = 0.0
        return self.p.yaw_gain_per_rad * error - self.p.yaw_rate_damping_s * me.yaw_rate_rad_s


def _lateral(me: Pose, poses: dict[int, Pose]) -> dict[int, float]:
    """Each blimp's place to the right of me [m], as the operator sees the room."""
    return {k: lateral_of(me.yaw_rad, (me.north_m, me.east_m), (p.north_m, p.east_m))
            for k, p in poses.items()}


def _heading_error(me: Pose, point: tuple[float, float]) -> float:
    bearing = math.atan2(point[1] - me.east_m, point[0] - me.north_m)
    return (bearing - me.yaw_rad + math.pi) % (2 * math.pi) - math.pi
