"""The formation step (groundstation/formation.py) called as the pure function it is: a
non-leader follows at its slot while its track holds, searches otherwise (toward the last
bearing, at a fixed height, backing off late), and starts fresh loops for a new target; the
slot bearings of eq (8). Then what the Pipeline does with an exception: counted and alerted,
or raised where strict."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation import formation
from groundstation.app import Pipeline
from groundstation.config import Formation, Gains, sitl_config
from groundstation.control import FollowerState, SetpointMode
from groundstation.estimate import TrackEstimate
from groundstation.layout import BlimpEstimate
from groundstation.pilot import OperatorCommand, OperatorOutput
from groundstation.swarm import AlertKind, Role
from tests.groundstation.test_app import leader_frame

G, F = Gains(), Formation()


def track(distance=1.8, bearing=0.1, valid=True):
    return TrackEstimate(1, distance, 0.0, bearing, 0.0, 0.0, 0.0, valid, valid, 0.02)


def inputs(following=True, tr=None, height=1.1, target_height=1.25, slot=0.0, target=1):
    return formation.SlotInputs(following, target, tr, height, 0.0, target_height, slot)


STEP_CASES = [
    # (case, inputs, mode, forward force sign, torque sign, height target)
    # follows: too far and to the right -> forward and nose right, level with the target
    ("follows", inputs(tr=track(1.8, 0.1)), SetpointMode.FOLLOWER, 1, 1, 1.25 + F.height_offset_m),
    # the swarm says follow but the track is invalid: search, turning toward the last bearing
    # (none yet: the default direction, right), at the target's height
    ("no_track", inputs(tr=track(valid=False)), SetpointMode.FOLLOWER, 0, 1, 1.25),
    # searching with no target telemetry: at its own height where the search began
    ("search_own_height", inputs(following=False, target_height=None), SetpointMode.FOLLOWER,
     0, 1, 1.1),
]


@pytest.mark.parametrize("case,inp,mode,fsign,tsign,height", STEP_CASES,
                         ids=[c[0] for c in STEP_CASES])
def test_step(case, inp, mode, fsign, tsign, height):
    # one control period after the last step, the loops already on this target
    state, sp = formation.step(formation.SlotState(following=1, last_step_s=0.95), G, F, 2, inp,
                               1.0)
    assert sp.mode is mode
    assert (sp.force_x_n > 0) - (sp.force_x_n < 0) == fsign
    assert (sp.torque_z_nm > 0) - (sp.torque_z_nm < 0) == tsign
    assert sp.height_m == pytest.approx(height)
    assert state.last_step_s == 1.0


def test_search_turns_toward_the_last_bearing_and_keeps_its_start_height():
    s = formation.SlotState()
    s, _ = formation.step(s, G, F, 2, inputs(following=False, tr=track(bearing=-0.3)), 0.0)
    assert s.last_bearing == {1: -0.3}
    s, sp = formation.step(s, G, F, 2, inputs(following=False, target_height=None), 0.5)
    assert sp.torque_z_nm < 0                      # left, where it was last seen
    s, sp = formation.step(s, G, F, 2, inputs(following=False, height=0.6, target_height=None),
                           1.0)
    assert sp.height_m == pytest.approx(1.1)       # the height where the search began
    assert s.search_since_s == 0.0                 # it has searched since the first step


def test_search_backs_off_after_its_time():
    s = formation.SlotState()
    s, _ = formation.step(s, G, F, 2, inputs(following=False), 0.0)
    _, sp = formation.step(s, G, F, 2, inputs(following=False), F.search_backoff_after_s + 0.1)
    assert sp.force_x_n < 0 and sp.torque_z_nm == 0.0


def test_a_new_target_gets_fresh_loops():
    s = formation.SlotState()
    for k in range(10):
        s, _ = formation.step(s, G, F, 2, inputs(tr=track(2.5)), 0.05 * k)
    assert s.following == 1 and s.follower != FollowerState()
    s, sp = formation.step(s, G, F, 2, inputs(tr=track(2.5), target=3), 0.5)
    fresh, sp_fresh = formation.step(formation.SlotState(), G, F, 2,
                                     inputs(tr=track(2.5), target=3), 0.5)
    assert s.following == 3 and s.follower == fresh.follower and sp == sp_fresh


AHEAD = 0.4     # the camera's lever ahead of the centre (half the 0.8 m envelope)


@pytest.mark.parametrize("shape", ["triangle", "line", "column", "wedge"])
def test_every_shape_gives_distinct_slots_within_the_view(shape):
    f = replace(F, shape=shape)
    for n in range(2, 6):
        slots = formation.shape_slots(f, n)
        assert len(slots) == n
        places = [s.position(AHEAD) for s in slots]
        assert len(set(places)) == n                        # no two followers share a place
        assert all(abs(s.bearing_rad) <= f.slot_bearing_rad + 1e-12 for s in slots)
        assert all(s.range_m >= f.d_setpoint_m * math.cos(f.slot_bearing_rad) for s in slots)


def test_one_follower_and_the_paper_shape_keep_the_papers_setpoints():
    assert formation.shape_slots(F, 1) == (formation.Slot(F.d_setpoint_m, F.psi_setpoint_rad),)
    paper = formation.shape_slots(replace(F, shape="paper"), 3)
    assert {(s.range_m, s.bearing_rad) for s in paper} == {(1.5, 0.0)}


def test_the_default_triangle_has_no_occlusion_up_to_three_followers():
    for n in (2, 3):
        assert formation.occluded(formation.shape_slots(F, n), AHEAD) == []
    # a slot straight behind another on the same sight line is occluded (the check can fail)
    same_ray = [formation.Slot(1.5, 0.2), formation.Slot(2.4, 0.2)]
    assert formation.occluded(same_ray, AHEAD) == [(1, 0)]
    # two followers at 1.5 m on +-0.25 rad: 2 x 1.5 x sin 0.25 = 0.74 m apart (aligned)
    (x0, y0), (x1, y1) = (s.position(AHEAD) for s in formation.shape_slots(F, 2))
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(2 * 1.5 * math.sin(0.25))
    assert y0 < 0 < y1            # +bearing (leader to the right in its camera): the left slot


def test_slots_are_assigned_by_least_distance_and_unplaced_ones_fill_in_order():
    slots = formation.shape_slots(F, 2)
    left, right = (s.position(AHEAD) for s in slots)
    # blimp 2 is on the right, blimp 3 on the left: each takes the slot on its side
    got = formation.assign_slots(slots, (2, 3), AHEAD, {2: right, 3: left})
    assert got == {2: 1, 3: 0}
    assert formation.assignment_cost(got, slots, AHEAD, {2: right, 3: left}) == 0.0
    # nobody placed: swarm order; one placed: it chooses, the other takes what is left
    assert formation.assign_slots(slots, (2, 3), AHEAD, {}) == {2: 0, 3: 1}
    assert formation.assign_slots(slots, (2, 3), AHEAD, {3: right}) == {3: 1, 2: 0}


def _crossing(p, q, a, b):
    """Whether segment p-q crosses segment a-b (proper intersection)."""
    def side(u, v, w):
        return (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0])
    return side(p, q, a) * side(p, q, b) < 0 and side(a, b, p) * side(a, b, q) < 0


def test_slots_are_assigned_so_that_no_two_paths_cross():
    slots = formation.shape_slots(F, 2)
    left, right = (s.position(AHEAD) for s in slots)
    # both on the right (seen after a pivot): blimp 3 is nearly at the right slot, blimp 2
    # wider and ahead. Greedy by least pair cost gave 3 the right slot (its pair is the
    # cheapest) and sent 2 past it to the left; the least summed distance gives 2 the right
    # slot and 3 the left one
    places = {2: (right[0] + 0.4, right[1] + 0.6), 3: (right[0] - 0.2, right[1] - 0.2)}
    got = formation.assign_slots(slots, (2, 3), AHEAD, places)
    assert got == {2: 1, 3: 0}
    (p2, p3) = places[2], places[3]
    s2, s3 = (slots[got[k]].position(AHEAD) for k in (2, 3))
    assert not _crossing(p2, s2, p3, s3)
    swapped = {2: 0, 3: 1}                     # greedy's answer: more summed distance
    assert (formation.assignment_cost(got, slots, AHEAD, places)
            < formation.assignment_cost(swapped, slots, AHEAD, places))
    # four followers in a scrambled ring: never a crossing pair of paths
    rng = np.random.default_rng(3)
    slots4 = formation.shape_slots(F, 4)
    for _ in range(50):
        pos = {k: tuple(rng.uniform(-3.0, 1.0, 2)) for k in (2, 3, 4, 5)}
        got = formation.assign_slots(slots4, (2, 3, 4, 5), AHEAD, pos)
        assert sorted(got.values()) == [0, 1, 2, 3]
        paths = [(pos[k], slots4[got[k]].position(AHEAD)) for k in got]
        assert not any(_crossing(*paths[i], *paths[j])
                       for i in range(4) for j in range(i + 1, 4))


def estimate(sysid, x, y, heading=0.0, observable=True):
    return BlimpEstimate(sysid, x, y, heading, 1.2, np.eye(3) * 0.01, 0.01, True, observable,
                         0.1, 0.1)


def test_slot_command_falls_back_without_an_observable_layout():
    slot = formation.shape_slots(F, 2)[0]
    for own in (None, estimate(2, -1.0, 0.0, observable=False)):
        cmd = formation.slot_command(F, slot, AHEAD, own, [])
        assert (cmd.range_m, cmd.bearing_rad, cmd.mode) == (slot.range_m, slot.bearing_rad,
                                                              "fallback")


def test_slot_keeping_turns_toward_the_slots_side():
    slot = formation.shape_slots(F, 2)[0]               # the left slot (y < 0)
    x, y = slot.position(AHEAD)
    on = formation.slot_command(F, slot, AHEAD, estimate(2, x, y), [])
    assert on.mode == "slot" and on.bearing_rad == pytest.approx(slot.bearing_rad)
    # too far right: nose left, so the leader is asked further right in the camera
    right = formation.slot_command(F, slot, AHEAD, estimate(2, x, y + 0.1), [])
    assert right.bearing_rad == pytest.approx(slot.bearing_rad + F.slot_gain_rad_per_m * 0.1)
    far = formation.slot_command(F, slot, AHEAD, estimate(2, x, y + 5.0), [])
    # at most slot_turn_max_rad, and never past slot_bearing_max_rad (the frame edge)
    assert far.bearing_rad == pytest.approx(min(slot.bearing_rad + F.slot_turn_max_rad,
                                                F.slot_bearing_max_rad))
    # the error counts across the follower's own nose: one turned 180 deg from its leader,
    # 0.3 m right of the slot, has the slot on its own right: nose right, the leader further
    # left in its camera (the leader's frame's lateral error alone steered it the wrong way)
    back = formation.slot_command(F, slot, AHEAD, estimate(2, x, y + 0.3, heading=math.pi), [])
    assert back.bearing_rad == pytest.approx(slot.bearing_rad - F.slot_gain_rad_per_m * 0.3)
    # turned 90 deg right (nose along the leader's y): an error along the leader's x is across
    side = formation.slot_command(F, slot, AHEAD,
                                  estimate(2, x + 0.2, y, heading=math.pi / 2), [])
    assert side.bearing_rad == pytest.approx(slot.bearing_rad - F.slot_gain_rad_per_m * 0.2)


def test_a_follower_of_a_follower_keeps_its_slot_in_its_targets_frame():
    # blimp 3 follows blimp 2 (a follow tree), which is 2 m right of the leader and turned
    # 90 deg right. The layout is in the leader's frame; 3's slot is in 2's
    slot = formation.shape_slots(F, 1)[0]
    sx, sy = slot.position(AHEAD)
    tgt = estimate(2, 0.0, 2.0, heading=math.pi / 2)
    at = (tgt.x_m - sy, tgt.y_m + sx)          # R(90 deg) (sx, sy) + the target's place
    on = formation.slot_command(F, slot, AHEAD, estimate(3, *at, heading=math.pi / 2), [],
                                target=tgt)
    assert on.mode == "slot" and on.bearing_rad == pytest.approx(slot.bearing_rad)
    # 0.1 m to its own right of that (the leader's -x): nose left, the target further right
    off = formation.slot_command(F, slot, AHEAD,
                                 estimate(3, at[0] - 0.1, at[1], heading=math.pi / 2), [],
                                 target=tgt)
    assert off.bearing_rad == pytest.approx(slot.bearing_rad + F.slot_gain_rad_per_m * 0.1)
    # read in the leader's frame instead (the slot behind the leader) it would turn hard
    wrong = formation.slot_command(F, slot, AHEAD, estimate(3, *at, heading=math.pi / 2), [])
    assert abs(wrong.bearing_rad - slot.bearing_rad) > 0.1
    # a target the layout does not have observable: the paper's law at the slot
    lost = formation.slot_command(F, slot, AHEAD, estimate(3, *at, heading=math.pi / 2), [],
                                  target=replace(tgt, observable=False))
    assert lost.mode == "fallback"


def test_separation_backs_off_away_and_wins_over_slot_keeping():
    slot = formation.shape_slots(F, 2)[0]
    x, y = slot.position(AHEAD)
    own = estimate(2, x, y)
    # another follower 0.5 m to its right, level: inside the 0.5 m hull-to-hull margin. It
    # backs off with its nose turned away from the other's side (bearing setpoint higher: the
    # leader further right in its camera, the nose left), so that while it still drives on
    # toward its target it is carried away (docs/experiment.md "The regroup turned in
    # advance": turned toward the other, followers closing side by side ran into each other)
    cmd = formation.slot_command(F, slot, AHEAD, own, [own, estimate(3, x, y + 0.5)])
    assert cmd.mode == "separating"
    assert slot.range_m < cmd.range_m <= slot.range_m + F.separation_range_m
    nose = slot.bearing_rad - cmd.bearing_rad            # > 0: turned right
    assert -F.separation_turn_rad <= nose < 0            # left, away, within the bound
    left = formation.slot_command(F, slot, AHEAD, own, [estimate(3, x, y - 0.5)])
    assert slot.bearing_rad - left.bearing_rad > 0       # the other on its left: nose right
    # one well behind it: it moves on, closer to its target (by at most
    # separation_ahead_max_m), its nose turned away (flying on carries it away); the one
    # behind backs off
    behind = formation.slot_command(F, slot, AHEAD, own, [estimate(3, x - 1.0, y + 0.2)])
    assert behind.mode == "separating"
    assert slot.range_m - F.separation_ahead_max_m <= behind.range_m < slot.range_m
    assert behind.bearing_rad > slot.bearing_rad         # nose left, away from it
    # right behind it, nearly touching: the step ahead is bounded
    close = formation.slot_command(F, slot, AHEAD, own, [estimate(3, x - 0.45, y)])
    assert close.range_m == pytest.approx(slot.range_m - F.separation_ahead_max_m)
    # far enough apart: slot keeping
    clear = formation.slot_command(F, slot, AHEAD, own, [estimate(3, x, y + 1.0)])
    assert clear.mode == "slot"
    # an unplaced blimp is not pushed against
    ghost = replace(estimate(3, x, y + 0.3), placed=False)
    assert formation.slot_command(F, slot, AHEAD, own, [ghost]).mode == "slot"


def test_the_asked_for_new_leader_holds_with_its_old_leader_straight_ahead():
    slot = formation.shape_slots(F, 2)[0]
    x, y = slot.position(AHEAD)
    own = estimate(2, x - 0.6, y + 0.5)              # off its slot: slot keeping would steer
    keep = formation.slot_command(F, slot, AHEAD, own, [])
    assert keep.mode == "slot" and keep.bearing_rad != slot.bearing_rad
    hold = formation.slot_command(F, slot, AHEAD, own, [], hold=True)
    assert (hold.range_m, hold.bearing_rad, hold.mode) == (slot.range_m, 0.0, "holding")
    # one behind it: it is not moved on toward the pivoting leader (a free follower is)
    behind = [estimate(3, x - 1.6, y + 0.6)]
    assert formation.slot_command(F, slot, AHEAD, own, behind).range_m < slot.range_m
    assert formation.slot_command(F, slot, AHEAD, own, behind, hold=True).range_m \
        >= slot.range_m
    # one beside it: it still backs off (separation wins over holding too)
    beside = formation.slot_command(F, slot, AHEAD, own, [estimate(3, x - 0.6, y + 1.0)],
                                    hold=True)
    assert beside.mode == "separating" and beside.range_m > slot.range_m


def test_look_round_turns_once_round_then_hands_back():
    lr, yaw, t = formation.LookRound(), 0.3, 0.0
    lr, cmd = formation.look_round_step(lr, F, 1, None, OperatorCommand(vertical=0.2), t)
    assert lr.phase == "pending" and cmd.yaw == 0.0          # no yaw yet: nothing to count
    turns = 0
    while lr.phase != "done":
        lr, cmd = formation.look_round_step(lr, F, 1, yaw, OperatorCommand(vertical=0.2), t)
        if lr.phase == "turning":
            assert cmd.yaw == F.look_round_stick and cmd.vertical == 0.2
            turns += 1
        yaw, t = formation.wrap(yaw + 0.1), t + 0.05
    assert lr.why == "once round" and lr.turned_rad >= 2 * math.pi and turns >= 62
    lr2, cmd = formation.look_round_step(lr, F, 1, yaw, OperatorCommand(), t)
    assert lr2 == lr and cmd.yaw == 0.0


def test_look_round_brings_the_leader_to_rest_on_its_starting_heading():
    # a lightly damped yaw (the airframe's: let go at full turn rate it coasts on for many
    # seconds): yaw'' = a * stick - c * yaw'; the gyro's yaw and rate fed back
    a, c, dt = 1.2, 0.25, 0.05
    lr, t, yaw0 = formation.LookRound(), 0.0, 0.4
    yaw, rate, seen = yaw0, 0.0, 0.0
    while lr.phase != "done" and t < 30.0:
        lr, cmd = formation.look_round_step(lr, F, 1, formation.wrap(yaw), OperatorCommand(), t,
                                            rate, returns=True)
        rate += (a * cmd.yaw - c * rate) * dt
        yaw += rate * dt
        seen = max(seen, yaw - yaw0)
        t += dt
    assert lr.phase == "done" and lr.why == "once round", lr
    assert seen >= 2 * math.pi - 0.2                # once round: every follower swept
    assert abs(formation.wrap(yaw - yaw0)) <= formation.LOOK_ROUND_SETTLED_RAD + 0.01
    assert abs(rate) <= formation.LOOK_ROUND_SETTLED_RAD_S + 0.01
    # let go there, it stays (within a degree over 10 s); let go at the full circle (the
    # look-round without its return), the same airframe coasts on by tens of degrees
    drift = yaw
    for _ in range(200):
        rate += -c * rate * dt
        drift += rate * dt
    assert abs(drift - yaw) < math.radians(1.0)
    lr, yaw, rate, t = formation.LookRound(), yaw0, 0.0, 0.0
    while lr.phase != "done":
        lr, cmd = formation.look_round_step(lr, F, 1, formation.wrap(yaw), OperatorCommand(), t,
                                            rate)
        rate += (a * cmd.yaw - c * rate) * dt
        yaw += rate * dt
        t += dt
    for _ in range(200):
        rate += -c * rate * dt
        yaw += rate * dt
    assert formation.wrap(yaw - yaw0) > math.radians(60.0)


@pytest.mark.parametrize("why,leader,command", [
    ("the operator flies", 1, {"forward": 0.3}),
    ("the operator flies", 1, {"yaw": -0.2}),
    ("the lead passed on", 2, {}),
])
def test_look_round_ends_at_a_stick_or_a_new_leader(why, leader, command):
    lr, _ = formation.look_round_step(formation.LookRound(), F, 1, 0.0, OperatorCommand(), 0.0)
    lr, cmd = formation.look_round_step(lr, F, leader, 0.1, OperatorCommand(**command), 0.05)
    assert lr.phase == "done" and lr.why == why
    assert cmd == OperatorCommand(**command)


@pytest.mark.parametrize("strict", [True, False])
def test_a_controller_exception_is_never_a_silent_hold(strict):
    # a controller bug: a gain that is not a number (TypeError inside the distance PID)
    base = sitl_config(2)
    gains = replace(base.gains, distance=replace(base.gains.distance, kp="0.4"))
    cfg = replace(base, gains=gains)
    pipe = Pipeline(cfg, strict=strict)
    out = OperatorOutput(OperatorCommand())
    for k in range(20):                             # blimp 2 sees the leader and follows it
        t = k / 20
        pipe.on_frame(2, t, leader_frame(cfg, 1.8, 0.1, seed=k))
        if strict and pipe.swarm.role(2) is Role.FOLLOWER:
            with pytest.raises(TypeError):
                pipe.step(t, out)
            return
        sps = pipe.step(t, out)
    assert not strict
    assert sps[2].mode is SetpointMode.HOLD and pipe.controller_errors > 0
    alerts = [a for a in pipe.alerts(t) if a.kind is AlertKind.CONTROLLER_ERROR]
    assert [a.sysid for a in alerts] == [2] and "TypeError" in alerts[0].text
    assert sps[1].mode is SetpointMode.OPERATOR and math.isfinite(sps[1].force_x_n)


@pytest.mark.parametrize("share", [1.0, 0.5])
def test_a_follower_adds_the_force_its_leader_was_sent(share):
    # the same frames and sticks with the feed-forward off and on: the follower's force differs
    # by exactly share x the force the leader was sent in that step (the layout has no
    # relative heading of them: the whole force), and nothing else of its setpoint differs
    base = sitl_config(2)
    out = OperatorOutput(OperatorCommand(forward=0.2))     # the sum below the force limit
    runs = []
    for k_ff in (0.0, share):
        pipe = Pipeline(replace(base, formation=replace(base.formation,
                                                        thrust_feed_forward=k_ff)))
        sps = []
        for k in range(30):
            t = k / 20
            pipe.on_frame(2, t, leader_frame(base, 1.8, 0.1, seed=k))
            sps.append(pipe.step(t, out))
        runs.append(sps)
    followed = 0
    for off, on in zip(*runs, strict=True):
        assert off[1] == on[1] and off[1].force_x_n > 0.0
        if on[2].mode is SetpointMode.FOLLOWER:
            followed += 1
            assert on[2].force_x_n == pytest.approx(off[2].force_x_n + share * on[1].force_x_n)
            assert replace(on[2], force_x_n=0.0) == replace(off[2], force_x_n=0.0)
    assert followed > 10


# -- the handover and the directed search (docs/groundstation.md "The handover") -------------

def test_sight_line_is_range_and_bearing_from_the_camera():
    # the observer 1 m to the leader's right, facing the leader's right (+90 deg); the target
    # 2 m ahead of the leader: seen 1 m ahead of the camera's centre line ... to its left
    own, tgt = estimate(2, 0.0, 1.0, heading=math.pi / 2), estimate(3, 2.0, 0.0)
    rng, bearing = formation.sight_line(own, tgt, 0.4)
    # in own's frame: ahead = y_leader - 1 = -1, right = -(x) ... (dx, dy) = (-1 - 0.4, -2)
    assert rng == pytest.approx(math.hypot(1.4, 2.0))
    assert bearing == pytest.approx(math.atan2(-2.0, -1.4))
    # unplaced, or placed too loosely: no line
    loose = BlimpEstimate(3, 2.0, 0.0, 0.0, 1.2, np.eye(3), 1.0, True, False, 1.0, 1.0)
    assert formation.sight_line(own, loose, 0.4) is None
    assert formation.sight_line(None, tgt, 0.4) is None


@pytest.mark.parametrize("bearing,rate,expect", [
    (-2.8, 0.0, -1.0),        # behind on the left: full stick left (the short way)
    (2.8, 0.0, 1.0),          # behind on the right: full stick right
    (0.2, 0.0, 0.5),          # near: proportional
    (0.2, 1.0, 0.5 - 0.8),    # turning fast toward it: damped, it brakes
])
def test_handover_yaw_turns_the_short_way_and_brakes(bearing, rate, expect):
    assert formation.handover_yaw(F, (2.0, bearing), rate) == pytest.approx(expect)
    assert formation.handover_yaw(F, None, rate) is None


@pytest.mark.parametrize("line,bearing", [
    ((1.2, 1.4), -F.regroup_pre_turn_rad),    # the leader placed on its right: nose right,
    ((1.2, -2.0), F.regroup_pre_turn_rad),    # whom it follows on the left of its frame
    ((1.2, 0.4), None),                       # near the axis: it turns there when it regroups
    (None, None),                             # the layout does not place both
])
def test_a_blimp_kept_on_the_old_leader_turns_toward_the_new_one(line, bearing):
    cmd = formation.SlotCommand(1.5, 0.05, "slot")
    out = formation.pre_turn(F, cmd, line)
    if bearing is None:
        assert out == cmd
    else:
        assert out == formation.SlotCommand(1.5, pytest.approx(bearing), "pre-turn")
        # within the frame, short of the edge guard
        assert abs(out.bearing_rad) <= min(F.slot_bearing_max_rad, F.edge_guard_rad)
    assert formation.pre_turn(replace(F, regroup_pre_turn_rad=0.0), cmd, line) == cmd


def search_step(state, t, predicted, tr=None):
    inp = replace(inputs(following=False, tr=tr, target_height=None), predicted=predicted)
    return formation.step(state, G, F, 2, inp, t)


def test_directed_search_turns_toward_the_layout_then_scans():
    s = formation.SlotState()
    s, sp = search_step(s, 0.0, (2.0, -2.0))          # placed behind on the left
    assert sp.torque_z_nm < 0                        # (the default scan turns right)
    s, sp = search_step(s, F.search_directed_s - 0.1, (2.0, -2.0))
    assert sp.torque_z_nm < 0
    # nothing found in the window: the scan, whatever the layout says
    s, sp = search_step(s, F.search_directed_s + 0.1, (2.0, -2.0))
    assert sp.torque_z_nm > 0


@pytest.mark.parametrize("bearing,rate,expect", [
    (-2.0, 0.0, -1.0),        # placed behind on the left: the yaw loop's full torque left
    (0.2, 0.0, 0.5),          # near the axis: proportional
    (0.2, 1.0, 0.5 - 0.8),    # turning fast toward it: it brakes
])
def test_directed_search_turns_straight_to_the_placed_bearing_and_brakes(bearing, rate,
                                                                          expect):
    inp = replace(inputs(following=False, target_height=None), predicted=(2.0, bearing),
                  own_yaw_rate_rad_s=rate)
    _, sp = formation.step(formation.SlotState(), G, F, 2, inp, 0.0)
    assert sp.torque_z_nm == pytest.approx(expect * F.search_directed_torque_nm)
    assert F.search_directed_torque_nm > G.yaw.out_max     # the airframe's, not the loop's
    # search_directed_torque_nm 0: the yaw loop's limit
    _, sp = formation.step(formation.SlotState(), G,
                           replace(F, search_directed_torque_nm=0.0), 2, inp, 0.0)
    assert sp.torque_z_nm == pytest.approx(expect * G.yaw.out_max)
    # without the gyro's rate, or with the gain 0: the scan's fixed torque toward it
    for f, r in ((F, None), (replace(F, search_directed_gain_per_rad=0.0), rate)):
        _, sp = formation.step(formation.SlotState(), G, f, 2,
                               replace(inp, own_yaw_rate_rad_s=r), 0.0)
        assert sp.torque_z_nm == pytest.approx(math.copysign(G.search_torque_nm, bearing))


def test_directed_search_backs_away_from_a_target_too_near_to_see():
    _, sp = search_step(formation.SlotState(), 0.0, (0.6, 0.1))
    assert sp.force_x_n < 0 and sp.torque_z_nm == 0.0
    _, sp = search_step(formation.SlotState(), 0.0, (0.6, 1.2))   # near but aside: turns
    assert sp.torque_z_nm > 0 and sp.force_x_n == 0.0


def test_a_target_seen_a_moment_ago_is_searched_where_it_left_the_view():
    s = formation.SlotState()
    s, _ = search_step(s, 0.0, None, tr=track(bearing=0.5))      # seen on the right
    s, sp = search_step(s, 1.0, (2.0, -2.0))                     # the layout says left
    assert sp.torque_z_nm > 0
    s, sp = search_step(s, 1.0 + F.search_recent_s + 0.1, (2.0, -2.0))
    assert sp.torque_z_nm < 0


def test_a_target_lost_near_the_middle_of_the_frame_is_searched_where_the_layout_says():
    # hidden behind another blimp near the frame's middle: its last bearing says no side
    s = formation.SlotState()
    s, _ = search_step(s, 0.0, None, tr=track(bearing=0.05))
    s, sp = search_step(s, 1.0, (2.0, -2.0))
    assert sp.torque_z_nm < 0


@pytest.mark.parametrize("speed,expect", [
    ((0.8, 0.05), -0.45),      # coasting on: the most reverse stick it may take
    ((0.1, 0.05), -0.2),       # slowing: in proportion (2.0 per m/s here)
    ((-0.2, 0.05), 0.0),       # already backing: it is not driven
    ((0.8, 0.3), 0.0),         # a speed the layout is not sure of: nothing
    (None, 0.0),               # no speed at all: nothing
])
def test_handover_brake_reverses_only_a_known_forward_speed(speed, expect):
    braking = replace(F, handover_brake_per_m_s=2.0)
    assert formation.handover_brake(braking, speed) == pytest.approx(expect)
    assert formation.handover_brake(F, speed) == 0.0      # off by default


def test_follow_tree_fills_the_leader_then_chains_behind_whom_each_sees():
    f = replace(Formation(), tree_leader_children=2, tree_children=1, tree_depth_max=2)
    # a V behind the leader (1): 2 and 3 nearest, 4 behind 2, 5 behind 3, 6 behind 4
    places = {2: (-1.5, -0.5), 3: (-1.5, 0.5), 4: (-3.0, -0.8), 5: (-3.0, 0.8),
              6: (-4.5, -1.0)}
    everyone = lambda o, g: True                                          # noqa: E731
    tree = formation.follow_tree(f, 1, (2, 3, 4, 5, 6), places, everyone)
    assert tree[2] == tree[3] == 1
    assert (tree[4], tree[5]) == (2, 3)           # the nearest with room, ahead of it
    assert tree[6] == 1                           # 4 is as deep as allowed, 2 and 3 full:
    deeper = formation.follow_tree(replace(f, tree_depth_max=3), 1, (2, 3, 4, 5, 6), places,
                                   everyone)      # ... the leader takes it; one deeper, 4 does
    assert deeper[6] == 4
    # whom a blimp sees decides: 4 cannot see 2, so it takes 3 (4 and 5 are as near the
    # leader, the swarm order puts 4 first), and 5 takes 2
    blind = formation.follow_tree(f, 1, (2, 3, 4, 5, 6), places, lambda o, g: (o, g) != (4, 2))
    assert blind[4] == 3 and blind[5] == 2
    # it keeps whom it follows where that is still allowed (no flapping), even if nearer ones
    # have room: 4 stays behind 3
    kept = formation.follow_tree(f, 1, (2, 3, 4, 5, 6), places, everyone, {4: 3, 5: 2})
    assert (kept[4], kept[5]) == (3, 2)
    # never behind one less than a hull length ahead of it; unplaced: the leader
    odd = formation.follow_tree(f, 1, (2, 3, 4), {2: (-1.5, 0.0), 3: (-1.4, 0.3),
                                                  4: (-1.6, 2.0)}, everyone)
    assert odd == {2: 1, 3: 1, 4: 1}
    assert formation.follow_tree(f, 1, (2, 3, 4), {}, everyone) == {2: 1, 3: 1, 4: 1}
    # the result is a tree: every chain ends at the leader within the depth bound
    for plan in (tree, deeper, blind, kept):
        for s in plan:
            hops, b = 0, s
            while b != 1:
                b, hops = plan[b], hops + 1
            assert hops <= 3


def test_follow_tree_keeps_a_parent_it_sees_through_the_leaders_turn():
    # the leader has turned 90 deg left: in its frame its pair and 4, behind 2, all stand to
    # its right, 4 no longer a hull length behind 2 along the leader's new heading. 4 keeps 2
    # (it still sees it); a blimp that did not follow 2 is not given it from there
    f = replace(Formation(), tree_leader_children=2, tree_children=1)
    places = {2: (-0.8, 2.0), 3: (-0.2, 2.1), 4: (-0.7, 4.0)}
    everyone = lambda o, g: True                                          # noqa: E731
    assert formation.follow_tree(f, 1, (2, 3, 4), places, everyone, {4: 2})[4] == 2
    assert formation.follow_tree(f, 1, (2, 3, 4), places, everyone)[4] == 1
    # ... and only while it sees it
    assert formation.follow_tree(f, 1, (2, 3, 4), places, lambda o, g: (o, g) != (4, 2),
                                 {4: 2})[4] == 1


@pytest.mark.parametrize("n", [3, 4, 5])
def test_tree_leader_slots_wait_behind_the_leaders_own(n):
    # where the follow tree plans, a follower the tree found no parent for waits straight
    # behind one of the leader's tree_leader_children slots at d_setpoint, where it sees that
    # blimp at d_setpoint and the tree can take it; never in the triangle's third slot, which
    # looks at the leader through the pair's gap
    f, a = Formation(), 0.4
    q = f.tree_leader_children
    slots = formation.tree_leader_slots(f, n, a)
    assert slots[:q] == formation.shape_slots(f, q)
    assert len(slots) == max(n, 2 * q)
    for own, wait in zip(slots[:q], slots[q:2 * q], strict=True):
        (px, py), (wx, wy) = own.position(a), wait.position(a)
        assert (px - wx, wy) == (pytest.approx(a + f.d_setpoint_m), pytest.approx(py))
        assert abs(wait.bearing_rad) < abs(own.bearing_rad)    # the leader within its view
    assert formation.shape_slots(f, 3)[2] not in slots
    assert formation.tree_leader_slots(f, q, a) == formation.shape_slots(f, q)
    # the pipeline offers them where the tree plans (four blimps on), once a plan has placed
    # every follower (before it, through the look-round, the shape's own), never with three
    for blimps in (3, 4):
        pipe = Pipeline(sitl_config(blimps))
        lead = pipe.swarm.leader
        first = next(s for s in pipe.cfg.order if s != lead)
        pipe.slot_for(first, lead, 0.0)
        assert pipe._shape[lead] == formation.shape_slots(f, blimps - 1)
        pipe._tree_planned = True
        pipe.slot_for(first, lead, 0.05)
        assert pipe._shape[lead] == (
            formation.tree_leader_slots(f, blimps - 1, pipe.ahead[first]) if blimps > 3
            else formation.shape_slots(f, blimps - 1))


def _column_layout(leader: int, order):
    # every follower observable, one behind the other on the leader's axis, 1.6 m apart
    import numpy as np

    from groundstation.layout import BlimpEstimate, LayoutEstimate
    blimps, k = {}, 0
    for s in order:
        x = 0.0 if s == leader else -1.6 * (k := k + 1)
        blimps[s] = BlimpEstimate(s, x, 0.0, 0.0, 1.2, np.eye(3) * 1e-4, 0.01, True, True,
                                  0.01, 0.01)
    return LayoutEstimate(0.0, leader, blimps)


@pytest.mark.parametrize("case,retargeted", [
    ("placed only", False),        # a seen target is not traded for one the layout places
    ("placed only, lead passed", False),
    ("seen in view", True),
    ("seen at the edge", False),   # beyond TREE_VIEW_RAD: it is about to leave the frame
    ("lost whom it follows", True),  # nothing to keep: the placed one is taken
])
def test_the_tree_trades_a_seen_target_only_for_one_seen_in_view(case, retargeted):
    # six blimps, all following the leader; the tree plans chains (tree_leader_children), the
    # layout placing the planned parents in view (can_see). A blimp that holds a valid track
    # of whom it follows is re-targeted only to a parent it follows by its camera within
    # TREE_VIEW_RAD of its axis (docs/experiment.md "Six blimps: a seen parent in view")
    from groundstation import app as gs_app

    pipe = Pipeline(sitl_config(6))
    leader = pipe.swarm.leader
    order = pipe.cfg.order
    seen = case.startswith("seen")
    bearing = 0.5 if case == "seen at the edge" else 0.1
    assert 0.5 > gs_app.TREE_VIEW_RAD > 0.1
    pipe.has_track = lambda o, g, t: case != "lost whom it follows" or g != leader
    pipe.can_follow = lambda o, g, t: g == leader or seen
    pipe.estimate = lambda o, g, t: TrackEstimate(g, 1.6, 0.0, bearing, 0.0, 0.0, 0.01, True,
                                                  True, 0.02)
    pipe.can_see = lambda o, g, t: True
    pipe._layout_now = _column_layout(leader, order)
    t = 0.0
    if case.endswith("lead passed"):
        pipe._tree_leader = next(s for s in order if s != leader)  # it led until now
        pipe._plan_tree(t)                                          # the change is noted
    followers = [s for s in order if s != leader]
    changes = []
    pipe.swarm.retarget = lambda s, g, ts: changes.append((ts, s, g))
    while t < 20.0:
        t = round(t + 0.05, 2)
        pipe._plan_tree(t)
    to_followers = [(ts, s, g) for ts, s, g in changes if g != leader]
    if retargeted:
        assert to_followers and min(ts for ts, _, _ in to_followers) <= gs_app.TREE_REPLAN_S
        assert {s for _, s, _ in to_followers} <= set(followers)
    else:
        assert not to_followers


def test_chain_depth_counts_links_to_the_leader():
    follows = {2: 1, 3: 2, 4: 3, 5: 4, 6: 1}
    assert [formation.chain_depth(follows, 1, s) for s in (1, 2, 3, 4, 5, 6)] == [0, 1, 2, 3, 4, 1]
    assert formation.chain_depth({2: 3, 3: 2}, 1, 2) > 2       # a cycle never reaches it


def test_a_chain_deeper_than_the_bound_is_re_planned_whatever_it_keeps():
    # after a hand-over the old chains hang one link deeper: 1 <- 2 <- 3 <- 4 <- 5, each with a
    # valid track of whom it follows and no camera track of anyone else. The keep rules hold
    # every blimp within tree_depth_max (3) where it is; blimp 5, four links deep, takes the
    # plan's parent
    pipe = Pipeline(sitl_config(6))
    leader = pipe.swarm.leader
    order = [s for s in pipe.cfg.order if s != leader]
    assert pipe.cfg.formation.tree_depth_max == 3
    chain = [leader, *order[:4]]
    for parent, child in zip(chain, chain[1:], strict=False):
        pipe.swarm.s.follows[child] = parent
    pipe.has_track = lambda o, g, t: True
    pipe.can_follow = lambda o, g, t: False
    pipe.can_see = lambda o, g, t: True
    pipe._layout_now = _column_layout(leader, pipe.cfg.order)
    changes = []
    pipe.swarm.retarget = lambda s, g, ts: changes.append((s, g))
    for k in range(1, 41):
        pipe._plan_tree(round(0.05 * k, 2))
    deep = chain[4]
    assert changes and {s for s, _ in changes} == {deep}
    assert formation.chain_depth({**pipe.swarm.s.follows, **dict(changes)}, leader, deep) <= 3


def test_a_blimp_is_not_hung_below_a_parent_kept_deeper_than_planned():
    # the plan puts blimp c under b and b under a follower at depth 1, but b keeps whom it
    # follows now (a seen track; the planned parent only placed), three links deep: c under b
    # would be four links deep, so c stays where it is until b has moved
    pipe = Pipeline(sitl_config(6))
    leader = pipe.swarm.leader
    a, b, c, x, y = [s for s in pipe.cfg.order if s != leader]
    for child, parent in ((a, leader), (x, a), (b, x), (c, leader), (y, leader)):
        pipe.swarm.s.follows[child] = parent
    assert formation.chain_depth(pipe.swarm.s.follows, leader, b) == 3
    plan = {a: leader, b: a, c: b, x: leader, y: leader}
    pipe.has_track = lambda o, g, t: True
    pipe.can_follow = lambda o, g, t: (o, g) != (b, a)       # b cannot see its planned parent
    pipe.can_follow_in_view = pipe.can_follow
    pipe._layout_now = _column_layout(leader, pipe.cfg.order)
    changes = []
    pipe.swarm.retarget = lambda s, g, ts: changes.append((s, g))
    from groundstation import app as gs_app
    real = gs_app.formation.follow_tree
    gs_app.formation.follow_tree = lambda *args, **kw: plan
    try:
        pipe._plan_tree(gs_app.TREE_REPLAN_S)
    finally:
        gs_app.formation.follow_tree = real
    assert (c, b) not in changes and (b, a) not in changes
    assert (x, leader) in changes                                # the rest of the plan goes


@pytest.mark.parametrize("mode,blimps,returns", [
    ("auto", 3, False), ("auto", 4, True), ("auto", 5, True), ("on", 3, True),
    ("off", 6, False)])
def test_look_round_returns_where_the_follow_tree_plans(mode, blimps, returns):
    base = sitl_config(blimps)
    pipe = Pipeline(replace(base, formation=replace(base.formation, look_round_return=mode)))
    assert pipe.tree_active is (blimps - 1 > base.formation.tree_leader_children)
    assert pipe.look_round_returns is returns
