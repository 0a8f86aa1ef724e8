"""What each blimp that does not lead does, as a pure step with time passed in: follow (the
paper's eqs 5-8 cascade of control.py, at its slot), or search (rotate toward where the target
was last seen, level with it, backing away now and then: control.search_setpoint). The shape's
slots (shape_slots), who takes which (assign_slots) and the slot's range and bearing after slot
keeping and separation from the swarm layout (slot_command) are pure functions here too. The
ground station's Pipeline only wires them: it passes what the swarm, the tracks, the layout and
the telemetry say, and keeps the returned state. A change to how the formation flies goes here.
docs/groundstation.md "Formation shapes, slots and separation".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from groundstation.config import DEFAULT_ENVELOPE_LENGTH_M, SHAPES, Formation, Gains
from groundstation.control import (
    FollowerInputs,
    FollowerState,
    Setpoint,
    follower_step,
    search_setpoint,
)
from groundstation.estimate import TrackEstimate
from groundstation.layout import BlimpEstimate, wrap
from groundstation.pilot import OperatorCommand

# Without a last bearing of the target a search turns this way (positive: right, FRD).
DEFAULT_SEARCH_DIRECTION = 1.0


@dataclass(frozen=True)
class SlotState:
    """What the formation keeps of one blimp between steps."""
    follower: FollowerState = field(default_factory=FollowerState)
    following: int = 0                      # whose track the follower loops last ran on
    last_step_s: float | None = None
    last_bearing: Mapping[int, float] = field(default_factory=dict)  # target -> rad
    last_valid_s: Mapping[int, float] = field(default_factory=dict)  # target -> its time
    search_height_m: float | None = None    # height held since the search began [m]
    search_since_s: float | None = None     # when the search began


@dataclass(frozen=True)
class SlotInputs:
    """What the step sees of one non-leader at time t_s."""
    following: bool                  # the swarm says it follows (else it searches)
    target: int                      # whom it follows or searches for
    track: TrackEstimate | None      # its camera's track of the target
    own_height_m: float | None       # fresh telemetry, else None
    own_pitch_rad: float = 0.0
    target_height_m: float | None = None   # the target's own fresh telemetry
    slot_bearing_rad: float = 0.0    # psi_setpoint of eq (8): slot_command()
    slot_range_m: float | None = None  # d_setpoint of eq (5) at the slot (None: the paper's)
    # where the swarm layout places the target in this blimp's camera (sight_line), if it does
    predicted: tuple[float, float] | None = None    # (range [m], bearing [rad, > 0 right])
    own_yaw_rate_rad_s: float | None = None   # its gyro's, fresh telemetry (a directed turn)
    target_force_n: float = 0.0      # the target's forward force along its nose, fed forward


HULL_LENGTH_M = DEFAULT_ENVELOPE_LENGTH_M   # the envelope's length and diameter (the
HULL_DIAMETER_M = 0.4                       # separation ellipse, the occlusion check)


@dataclass(frozen=True)
class Slot:
    """One place of a shape: the range [m] and bearing [rad, > 0 right] of its leader as the
    follower's camera sees it while it flies the leader's heading."""
    range_m: float
    bearing_rad: float

    def position(self, camera_ahead_m: float) -> tuple[float, float]:
        """The follower's centre in the leader's frame (x ahead, y right) [m]: leader = centre
        + (a + r cos b, r sin b) for a follower flying the leader's heading."""
        return (-(camera_ahead_m + self.range_m * math.cos(self.bearing_rad)),
                -self.range_m * math.sin(self.bearing_rad))


def shape_slots(f: Formation, n: int) -> tuple[Slot, ...]:
    """The n slots of the formation's shape, nearest first. One follower: the paper's
    (d_setpoint, psi_setpoint) whatever the shape. Every follower sees its leader within
    +-slot_bearing_rad, so each slot's line of sight is its own ray from the leader (distinct
    bearings) where the shape allows: docs/groundstation.md gives the occlusion limits."""
    d, s, dr = f.d_setpoint_m, f.slot_bearing_rad, f.rank_spacing_m
    if n <= 1 or f.shape == "paper" or s == 0.0:
        return tuple(Slot(d, f.psi_setpoint_rad) for _ in range(n))
    out: list[Slot] = []
    if f.shape == "triangle":     # a pair at d, one behind between them, a narrower pair ...
        cycle = ((s, -s), (0.0,), (s / 2, -s / 2))
        rank = 0
        while len(out) < n:
            out += [Slot(d + rank * dr, b) for b in cycle[rank % 3]]
            rank += 1
    elif f.shape == "line":       # abreast, behind the leader: one x, bearings spread
        for k in range(n):
            b = s - 2.0 * s * k / (n - 1)
            out.append(Slot(d * math.cos(s) / math.cos(b), b))
    elif f.shape == "column":     # one behind the other, staggered so each sees past
        out = [Slot(d + k * dr, (s / 2) * (1 if k % 2 == 0 else -1)) for k in range(n)]
    elif f.shape == "wedge":      # a V of pairs, each rank narrower than the last
        rank = 0
        while len(out) < n:
            b = s if rank % 2 == 0 else s / 2
            out += [Slot(d + rank * dr, b), Slot(d + rank * dr, -b)]
            rank += 1
    else:
        raise ValueError(f"unknown shape {f.shape!r} (one of: {', '.join(SHAPES)})")
    return tuple(out[:n])


def tree_leader_slots(f: Formation, n: int, camera_ahead_m: float) -> tuple[Slot, ...]:
    """The leader's slots where the follow tree plans and more than tree_leader_children
    follow it (a follower the tree found no parent for): the shape's first
    tree_leader_children slots, then one straight behind each of them at d_setpoint (the
    slot of that blimp's own follower, as a slot of the leader: there the waiting blimp sees
    the one it will follow at d_setpoint, and the tree takes it), then the shape's own for
    any more. More slots than followers: assign_slots picks the nearest."""
    q = f.tree_leader_children
    if n <= q or q < 1:
        return shape_slots(f, n)
    base = shape_slots(f, q)
    out = list(base)
    for s in base:
        px, py = s.position(camera_ahead_m)
        cx = px - f.d_setpoint_m * math.cos(f.psi_setpoint_rad)   # the waiting one's camera
        cy = py - f.d_setpoint_m * math.sin(f.psi_setpoint_rad)
        out.append(Slot(math.hypot(cx, cy), math.atan2(-cy, -cx)))
    if n > len(out):
        out += shape_slots(f, n)[len(out):]
    return tuple(out)


def occluded(slots: Sequence[Slot], camera_ahead_m: float,
             hull_radius_m: float = HULL_DIAMETER_M / 2) -> list[tuple[int, int]]:
    """(k, j) for every slot k whose line of sight to the leader passes within a hull radius
    plus the leader's own half width of slot j's centre (j nearer the leader): the shapes'
    occlusion check, with every follower flying the leader's heading."""
    out = []
    for k, sk in enumerate(slots):
        cx, cy = sk.position(camera_ahead_m)
        cx += camera_ahead_m                              # the camera, the ray's start
        for j, sj in enumerate(slots):
            if j == k or sj.range_m >= sk.range_m:
                continue
            px, py = sj.position(camera_ahead_m)
            t = max(0.0, min(1.0, ((px - cx) * -cx + (py - cy) * -cy) / (cx * cx + cy * cy)))
            miss = math.hypot(cx + t * -cx - px, cy + t * -cy - py)
            if miss < hull_radius_m + HULL_DIAMETER_M / 2 * t:
                out.append((k, j))
    return out


def assign_slots(slots: Sequence[Slot], followers: Sequence[int], camera_ahead_m: float,
                 positions: Mapping[int, tuple[float, float]]) -> dict[int, int]:
    """follower -> slot index: the followers the layout places (positions, in the leader's
    frame) take the slots that minimise the summed distance from each to its slot (an optimal
    assignment, scipy's linear_sum_assignment). Summed distances, not squared ones, and not
    greedy: the straight paths of an optimal sum-of-distances assignment never cross, so no
    follower is sent across another's way (greedy by least pair cost did that: two followers
    on one side, the nearer took its slot and the other had to pass behind it). Followers
    without a place take the slots left, in swarm order."""
    places = [s.position(camera_ahead_m) for s in slots]
    placed = [f for f in followers if f in positions]
    out: dict[int, int] = {}
    if placed and places:
        cost = np.array([[math.hypot(positions[f][0] - q[0], positions[f][1] - q[1])
                          for q in places] for f in placed])
        rows, cols = linear_sum_assignment(cost)
        out = {placed[r]: int(c) for r, c in zip(rows, cols, strict=True)}
    free = [k for k in range(len(slots)) if k not in out.values()]
    for f in followers:
        if f not in out and free:
            out[f] = free.pop(0)
    return out


def chain_depth(follows: Mapping[int, int], leader: int, sysid: int) -> int:
    """How many links from sysid to the leader through whom each follows (follows: follower ->
    whom it follows); a chain that never reaches the leader (a cycle) counts past them all."""
    hops, b = 0, sysid
    while b != leader and hops <= len(follows):
        b, hops = follows.get(b, leader), hops + 1
    return hops


def follow_tree(f: Formation, leader: int, followers: Sequence[int],
                places: Mapping[int, tuple[float, float]], sees: Callable[[int, int], bool],
                current: Mapping[int, int] | None = None) -> dict[int, int]:
    """follower -> whom it follows: a tree rooted at the leader, for more followers than the
    leader takes. The followers the layout places (centres in the leader's frame) are taken
    nearest the leader first; each may follow a blimp with room (the leader:
    tree_leader_children; a follower: tree_children, and no deeper than tree_depth_max) that
    is nearer the leader than itself, a hull length or more ahead of it in the leader's frame
    (not asked of whom it follows now: through the leader's turn the leader's frame turns
    first, and a chain that stood straight behind its parent stands beside it there), and
    that it sees (`sees(follower, blimp)`: in its camera, or placed there). It keeps whom it
    follows now where that is allowed (no flapping), else takes the leader, else the nearest
    such blimp. A follower that fits nowhere, or that the layout does not place,
    follows the leader (as without a tree)."""
    current = current or {}
    dist = {s: math.hypot(*places[s]) for s in followers if s in places}
    order = sorted(dist, key=lambda s: (dist[s], followers.index(s)))
    out: dict[int, int] = {}
    children = {leader: 0, **{s: 0 for s in followers}}
    depth = {leader: 0}

    def allowed(s: int, p: int) -> bool:
        if p == leader:
            return children[p] < f.tree_leader_children and sees(s, p)
        return (p in depth and depth[p] < f.tree_depth_max and children[p] < f.tree_children
                and dist[p] < dist[s]
                and (p == current.get(s) or places[p][0] > places[s][0] + HULL_LENGTH_M)
                and sees(s, p))

    for s in order:
        now = current.get(s, leader)
        nearest = sorted((p for p in depth if p != leader),
                         key=lambda p: math.hypot(places[p][0] - places[s][0],
                                                  places[p][1] - places[s][1]))
        parent = next((p for p in (now, leader, *nearest) if p in depth and allowed(s, p)),
                      leader)
        out[s] = parent
        children[parent] += 1
        depth[s] = depth[parent] + 1
    for s in followers:
        out.setdefault(s, leader)
    return out


def assignment_cost(assignment: Mapping[int, int], slots: Sequence[Slot],
                    camera_ahead_m: float, positions: Mapping[int, tuple[float, float]]) -> float:
    """Sum of the distances [m] from each placed follower to its slot (what assign_slots
    minimises)."""
    total = 0.0
    for f, k in assignment.items():
        if f in positions and k < len(slots):
            q = slots[k].position(camera_ahead_m)
            total += math.hypot(positions[f][0] - q[0], positions[f][1] - q[1])
    return total


def in_body(own: BlimpEstimate, x_m: float, y_m: float) -> tuple[float, float]:
    """The point (x_m, y_m) of the leader's frame in own's body frame: (ahead, right) of own's
    centre [m]."""
    c, s = math.cos(own.heading_rad), math.sin(own.heading_rad)
    ex, ey = x_m - own.x_m, y_m - own.y_m
    return c * ex + s * ey, -s * ex + c * ey


PLACED_SIGMA_M = 0.5      # a layout position this well known (1 sigma) is used to steer by


@dataclass(frozen=True)
class SlotCommand:
    range_m: float
    bearing_rad: float
    mode: str            # "slot" (layout), "separating" (layout, a hull too near), "holding"
    # (the asked-for new leader), "pre-turn" (pre_turn), "fallback"


def slot_command(f: Formation, slot: Slot, camera_ahead_m: float, own: BlimpEstimate | None,
                 others: Iterable[BlimpEstimate],
                 target: BlimpEstimate | None = None, hold: bool = False) -> SlotCommand:
    """The range and bearing setpoints of eqs (5) and (8) for a follower at `slot`.
    The layout is in the leader's frame; the slot is in the frame of whom the follower follows:
    `target`, its layout estimate, when that is not the leader (a follow tree), else None.
    Without an observable layout estimate of its own (or of a target that is not the leader):
    the slot's, unchanged (the paper's distance/bearing following at the slot: "fallback").
    With one:
    - separation first: each other blimp placed by the layout, in the follower's body frame
      (dx ahead, dy right), is inside the ellipse of semi-axes (L + m, D + m) (hull length L,
      diameter D, margin m) when q = |(dx / (L + m), dy / (D + m))| < 1; with p = 1 - q, one
      ahead or beside (dx > -D) pushes the range setpoint back by p * separation_range_m, one
      behind lets it move on toward its target; either turns the nose away from the other's
      side by p * separation_turn_rad (a follower still driving on when the other comes
      alongside is then carried away from it);
    - else slot keeping: the slot's error across the follower's own nose (the leader's frame's
      lateral error for a follower turned like its leader) turns the nose toward the slot by
      clamp(slot_gain * e, +-slot_turn_max_rad), which moves it sideways while it moves (a
      blimp moves along its nose);
    the bearing setpoint then stays within +-slot_bearing_max_rad."""
    if own is None or not own.observable or (target is not None and not target.observable):
        return SlotCommand(slot.range_m, slot.bearing_rad, "fallback")
    m = f.separation_margin_m
    back, ahead, turn = 0.0, 0.0, 0.0
    for o in others:
        if o.sysid == own.sysid or not o.placed or not o.position_sigma_m < PLACED_SIGMA_M:
            continue
        dx, dy = in_body(own, o.x_m, o.y_m)
        q = math.hypot(dx / (HULL_LENGTH_M + m), dy / (HULL_DIAMETER_M + m))
        if q >= 1.0:
            continue
        push = 1.0 - q
        side = math.copysign(push * f.separation_turn_rad, dy if dy != 0 else 1.0)
        if dx > -HULL_DIAMETER_M:
            # it backs off, nose away from the other's side: two followers that close on each
            # other side by side are still driving on toward their target when the push
            # begins (toward the other's side, as before, steered them into each other)
            back = max(back, push * f.separation_range_m)
            turn -= side
        elif not hold:
            # the other is behind: it moves on, closer to its target, nose away from the other
            # (not the asked-for new leader: nearer the pivoting leader it is no longer seen)
            ahead = max(ahead, push * f.separation_range_m)
            turn -= side
    lim = f.slot_bearing_max_rad
    if back > 0.0 or ahead > 0.0 or turn != 0.0:
        turn = max(-f.separation_turn_rad, min(f.separation_turn_rad, turn))
        bearing = max(-lim, min(lim, slot.bearing_rad - turn))
        step = back if back > 0.0 else -min(ahead, f.separation_ahead_max_m)
        return SlotCommand(slot.range_m + step, bearing, "separating")
    if hold:
        # the asked-for new leader while the old one pivots to face it: it stays where it is
        # (range and bearing, no slot keeping), seen whole, and sends no one across its way
        return SlotCommand(slot.range_m, 0.0, "holding")
    x_slot, y_slot = slot.position(camera_ahead_m)
    if target is not None:      # the slot in the target's frame, into the leader's
        ct, st = math.cos(target.heading_rad), math.sin(target.heading_rad)
        x_slot, y_slot = (target.x_m + ct * x_slot - st * y_slot,
                          target.y_m + st * x_slot + ct * y_slot)
    # the slot's error across the follower's own nose: a turn moves it that way as it flies on
    # (for a follower turned like its leader, the leader's frame's lateral error)
    _, across = in_body(own, x_slot, y_slot)
    turn = max(-f.slot_turn_max_rad, min(f.slot_turn_max_rad, f.slot_gain_rad_per_m * across))
    return SlotCommand(slot.range_m, max(-lim, min(lim, slot.bearing_rad - turn)), "slot")


def pre_turn(f: Formation, cmd: SlotCommand,
             leader_line: tuple[float, float] | None) -> SlotCommand:
    """The regroup turned in advance: a blimp kept on whom it followed through a handover
    (Swarm.regroups), whose layout places the leader at leader_line (sight_line: range,
    bearing) beyond regroup_pre_turn_from_rad of its camera's axis, holds whom it follows
    regroup_pre_turn_rad on the far side of its frame (bearing setpoint -pre * sign of the
    leader's bearing): it is turned that much toward the leader before it regroups, and its
    turn without a target in view is that much shorter. Else cmd unchanged."""
    pre = f.regroup_pre_turn_rad
    if pre <= 0.0 or leader_line is None or abs(leader_line[1]) <= f.regroup_pre_turn_from_rad:
        return cmd
    return SlotCommand(cmd.range_m, -math.copysign(pre, leader_line[1]), "pre-turn")


def sight_line(own: BlimpEstimate | None, target: BlimpEstimate | None,
               camera_ahead_m: float) -> tuple[float, float] | None:
    """(range [m], bearing [rad, > 0 right]) of target from own's camera (camera_ahead_m ahead
    of its centre) in the swarm layout, or None when the layout does not place both (and, for
    own, its heading) to PLACED_SIGMA_M."""
    if (own is None or target is None or not own.placed or not target.placed
            or not own.position_sigma_m < PLACED_SIGMA_M
            or not target.position_sigma_m < PLACED_SIGMA_M
            or not own.heading_sigma_rad < 0.5):
        return None
    dx, dy = in_body(own, target.x_m, target.y_m)
    dx -= camera_ahead_m
    return math.hypot(dx, dy), math.atan2(dy, dx)


def handover_yaw(f: Formation, line: tuple[float, float] | None,
                 yaw_rate_rad_s: float) -> float | None:
    """The automatic handover's yaw stick for the old leader while a switch is pending: toward
    the new leader's bearing in its camera from the layout (sight_line; atan2, so the short
    way), handover_gain_per_rad per rad, damped by the gyro yaw rate, within +-1. None without
    a placement (the operator yaws, the paper's way)."""
    if line is None:
        return None
    return turn_stick(f.handover_gain_per_rad, f.handover_damping_s, line[1], yaw_rate_rad_s)


BRAKE_SIGMA_M_S = 0.25   # the handover brakes on a layout speed no less certain than this


def handover_brake(f: Formation, speed: tuple[float, float] | None) -> float:
    """The automatic handover's forward stick for the old leader while it turns: a reverse
    stick of handover_brake_per_m_s per m/s of the speed along its nose that the layout
    estimates (SwarmLayout.forward_speed), within handover_brake_max, so that it pivots where
    it is instead of coasting on (the fins and hull then damp the turn less, and it does not
    drift away from the new leader it turns to face). 0 when the layout has no speed of it, the
    speed's sigma is BRAKE_SIGMA_M_S or more, or it is not moving forward: never drives it."""
    if speed is None or f.handover_brake_per_m_s <= 0.0:
        return 0.0
    v, sigma = speed
    if not (math.isfinite(v) and sigma < BRAKE_SIGMA_M_S) or v <= 0.0:
        return 0.0
    return -min(f.handover_brake_max, f.handover_brake_per_m_s * v)


def turn_stick(gain_per_rad: float, damping_s: float, bearing_rad: float,
               yaw_rate_rad_s: float) -> float:
    """A turn toward a bearing that arrives facing it: gain per rad of the bearing, less
    damping per rad/s of the gyro rate, within +-1 (the handover's stick, the directed
    search's share of the yaw loop's torque)."""
    return max(-1.0, min(1.0, gain_per_rad * bearing_rad - damping_s * yaw_rate_rad_s))


@dataclass(frozen=True)
class LookRound:
    """The start-up look-round of one leader: "pending" (no yaw yet), "turning", "returning"
    (the last quarter: brought to rest on its starting heading), or "done" (back on it, timed
    out, overridden by the operator, or the lead passed on)."""
    leader: int = 0
    phase: str = "pending"
    turned_rad: float = 0.0
    last_yaw_rad: float | None = None
    since_s: float | None = None
    why: str = ""
    start_yaw_rad: float | None = None   # the gyro yaw it turned from, and returns to
    settled_since_s: float | None = None  # on that heading and at rest since


OVERRIDE_STICK = 0.05     # a forward or yaw stick beyond this is the operator flying
# A returning look-round's last quarter steers back onto the starting heading (turn_stick with
# the handover's gain and damping) and ends once within these, for LOOK_ROUND_SETTLE_S: a blimp
# let go at the end of the circle coasts on (its yaw is lightly damped: 130 deg in 10 s
# measured), and the first leg begins with the operator turning it back, the followers' slots
# swinging round with it
LOOK_ROUND_RETURN_RAD = 0.5 * math.pi
LOOK_ROUND_SETTLED_RAD = math.radians(3.0)
LOOK_ROUND_SETTLED_RAD_S = math.radians(3.0)
LOOK_ROUND_SETTLE_S = 0.5


def look_round_step(lr: LookRound, f: Formation, leader: int, yaw_rad: float | None,
                    command: OperatorCommand, t_s: float,
                    yaw_rate_rad_s: float | None = None,
                    returns: bool = False) -> tuple[LookRound, OperatorCommand]:
    """The leader's command during the start-up look-round: the operator's, with the yaw stick
    at look_round_stick until the gyro yaw has turned a full circle; then it lets go (the
    followers hold: the leader turns about its own centre). With `returns` (and a gyro rate):
    at look_round_stick for three quarters, then steered back onto the yaw it started from
    (turn_stick, the handover's gain and damping on the gyro rate, within +-look_round_stick)
    until it rests there (within LOOK_ROUND_SETTLED_RAD and LOOK_ROUND_SETTLED_RAD_S for
    LOOK_ROUND_SETTLE_S): once round, facing where the operator left it, where let go it
    coasts on (Formation.look_round_return). Its camera sweeps the followers that watch it, so
    the layout sees each pair mutually (layout._mutual): every relative heading, hence every
    follower's place and slot, before the leader first moves. Ends there, after
    look_round_timeout_s, at the operator's first forward or yaw stick, or when another blimp
    leads."""
    if lr.phase == "done":
        return lr, command
    if f.look_round_stick == 0.0:
        return replace(lr, phase="done", why="off"), command
    if lr.leader and leader != lr.leader:
        return replace(lr, phase="done", why="the lead passed on"), command
    if abs(command.forward) > OVERRIDE_STICK or abs(command.yaw) > OVERRIDE_STICK:
        return replace(lr, leader=leader, phase="done", why="the operator flies"), command
    if yaw_rad is None:
        return replace(lr, leader=leader), command
    if lr.phase == "pending":
        lr = replace(lr, leader=leader, phase="turning", last_yaw_rad=yaw_rad, since_s=t_s,
                     start_yaw_rad=yaw_rad)
    turned = lr.turned_rad + abs(wrap(yaw_rad - lr.last_yaw_rad))
    lr = replace(lr, turned_rad=turned, last_yaw_rad=yaw_rad)
    if t_s - lr.since_s > f.look_round_timeout_s:
        return replace(lr, phase="done", why="timed out"), command
    rate = yaw_rate_rad_s if yaw_rate_rad_s is not None and math.isfinite(yaw_rate_rad_s) \
        else None
    if not returns or rate is None:
        if turned >= 2.0 * math.pi:
            return replace(lr, phase="done", why="once round"), command
        return lr, replace(command, yaw=f.look_round_stick)
    if lr.phase == "turning" and turned < 2.0 * math.pi - LOOK_ROUND_RETURN_RAD:
        return lr, replace(command, yaw=f.look_round_stick)
    error = wrap(lr.start_yaw_rad - yaw_rad)
    if abs(error) <= LOOK_ROUND_SETTLED_RAD and abs(rate) <= LOOK_ROUND_SETTLED_RAD_S:
        since = lr.settled_since_s if lr.settled_since_s is not None else t_s
        if t_s - since >= LOOK_ROUND_SETTLE_S:
            return replace(lr, phase="done", why="once round", settled_since_s=since), command
    else:
        since = None
    lim = f.look_round_stick
    stick = max(-lim, min(lim, turn_stick(f.handover_gain_per_rad, f.handover_damping_s,
                                          error, rate)))
    return (replace(lr, phase="returning", settled_since_s=since),
            replace(command, yaw=stick))


def leader_state(state: SlotState, t_s: float) -> SlotState:
    """The blimp leads: it follows nobody and searches for nobody."""
    return replace(state, following=0, last_step_s=t_s, search_height_m=None,
                   search_since_s=None)


def step(state: SlotState, gains: Gains, formation: Formation, sysid: int, inp: SlotInputs,
         t_s: float) -> tuple[SlotState, Setpoint]:
    """One step of a non-leader: (new state, its setpoint). Follows when the swarm says so and
    its track of the target is valid (fresh loops when the target changed), else searches."""
    dt = 0.0 if state.last_step_s is None else t_s - state.last_step_s
    state = replace(state, last_step_s=t_s)
    track, target = inp.track, inp.target
    if track is not None and track.valid:
        state = replace(state, last_bearing={**state.last_bearing, target: track.bearing_rad},
                        last_valid_s={**state.last_valid_s, target: t_s})
    if inp.following and track is not None and track.valid:
        follower = state.follower
        if state.following != target:
            follower, dt = FollowerState(), 0.0          # fresh loops for a new target
        inputs = FollowerInputs(track, inp.own_height_m, inp.own_pitch_rad, inp.target_height_m,
                                inp.target_force_n)
        follower, sp = follower_step(follower, gains, formation, sysid, inputs, dt,
                                     inp.slot_bearing_rad, inp.slot_range_m)
        return replace(state, follower=follower, following=target, search_height_m=None,
                       search_since_s=None), sp
    # Search level with whom it follows (its telemetry), else at the height where the search
    # began: a height target re-read from the altimeter every step holds nothing, and a
    # searching blimp sank to the floor that way.
    height0 = state.search_height_m
    if height0 is None and inp.own_height_m is not None:
        height0 = inp.own_height_m
    since = state.search_since_s if state.search_since_s is not None else t_s
    state = replace(state, following=0, search_height_m=height0, search_since_s=since)
    height = inp.target_height_m if inp.target_height_m is not None else height0
    # Toward where the target was last seen when that was a moment ago and near the frame's
    # edge (it left the frame on that side; one lost near the middle, hidden behind another
    # blimp, says no side); else, for the first search_directed_s, the directed search: toward
    # where the layout places it (the short way), backing away where it is straight ahead but
    # too near to be seen whole; else (no placement, or nothing found in that window: a wrong
    # layout is not followed for long) the scan toward where it was last seen, or
    # DEFAULT_SEARCH_DIRECTION
    close, torque = False, None
    direction = state.last_bearing.get(target, DEFAULT_SEARCH_DIRECTION)
    recent = (t_s - state.last_valid_s.get(target, -math.inf) <= formation.search_recent_s
              and abs(direction) >= formation.search_edge_rad)
    if not recent and inp.predicted is not None and t_s - since < formation.search_directed_s:
        rng, direction = inp.predicted
        close = rng < formation.search_close_m and \
            abs(direction) < formation.search_close_bearing_rad
        if formation.search_directed_gain_per_rad > 0.0 and inp.own_yaw_rate_rad_s is not None:
            # straight to the placed bearing at up to search_directed_torque_nm (else the yaw
            # loop's), braked by the gyro rate so that it arrives facing it (the handover's law)
            torque = turn_stick(formation.search_directed_gain_per_rad,
                                formation.search_directed_damping_s, direction,
                                inp.own_yaw_rate_rad_s) * (
                formation.search_directed_torque_nm or gains.yaw.out_max)
    return state, search_setpoint(sysid, gains, formation, height, direction, t_s - since,
                                  back_away=close, torque_nm=torque)
