"""What each blimp that does not lead does, as a pure step with time passed in: follow (the
paper's eqs 5-8 cascade of control.py, at its bearing slot), or search (rotate toward where the
target was last seen, level with it, backing away now and then: control.search_setpoint). The
ground station's Pipeline only wires it: it passes what the swarm, the tracks and the telemetry
say, and keeps the returned state. A change to how the formation flies goes here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from groundstation.config import Formation, Gains
from groundstation.control import (
    FollowerInputs,
    FollowerState,
    Setpoint,
    follower_step,
    search_setpoint,
)
from groundstation.estimate import TrackEstimate

# Without a last bearing of the target a search turns this way (positive: right, FRD).
DEFAULT_SEARCH_DIRECTION = 1.0


@dataclass(frozen=True)
class SlotState:
    """What the formation keeps of one blimp between steps."""
    follower: FollowerState = field(default_factory=FollowerState)
    following: int = 0                      # whose track the follower loops last ran on
    last_step_s: float | None = None
    last_bearing: Mapping[int, float] = field(default_factory=dict)  # target -> rad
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
    slot_bearing_rad: float = 0.0    # psi_setpoint of eq (8): slot_bearing()


def slot_bearing(formation: Formation, order: tuple[int, ...], follows: Mapping[int, int],
                 sysid: int, target: int) -> float:
    """psi_setpoint of eq (8) for this follower: the paper's psi_setpoint when it is the only one
    of its leader, else its slot +s, -s, +2s, ... by its rank in the swarm order."""
    mates = [s for s in order if s != target and follows[s] == target]
    if len(mates) < 2 or formation.slot_bearing_rad == 0.0:
        return formation.psi_setpoint_rad
    rank = mates.index(sysid)
    side = 1.0 if rank % 2 == 0 else -1.0
    return formation.psi_setpoint_rad + side * formation.slot_bearing_rad * (rank // 2 + 1)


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
        state = replace(state, last_bearing={**state.last_bearing, target: track.bearing_rad})
    if inp.following and track is not None and track.valid:
        follower = state.follower
        if state.following != target:
            follower, dt = FollowerState(), 0.0          # fresh loops for a new target
        inputs = FollowerInputs(track, inp.own_height_m, inp.own_pitch_rad, inp.target_height_m)
        follower, sp = follower_step(follower, gains, formation, sysid, inputs, dt,
                                     inp.slot_bearing_rad)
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
    direction = state.last_bearing.get(target, DEFAULT_SEARCH_DIRECTION)
    return state, search_setpoint(sysid, gains, formation, height, direction, t_s - since)
