"""The formation step (groundstation/formation.py) called as the pure function it is: a
non-leader follows at its slot while its track holds, searches otherwise (toward the last
bearing, at a fixed height, backing off late), and starts fresh loops for a new target; the
slot bearings of eq (8). Then what the Pipeline does with an exception: counted and alerted,
or raised where strict."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from groundstation import formation
from groundstation.app import Pipeline
from groundstation.config import Formation, Gains, sitl_config
from groundstation.control import FollowerState, SetpointMode
from groundstation.estimate import TrackEstimate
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


SLOT_CASES = [
    # (case, follows, sysid, slot in units of slot_bearing_rad)
    ("alone", {1: 0, 2: 1, 3: 2}, 2, 0),            # the only follower of its leader: psi = 0
    ("first_of_two", {1: 0, 2: 1, 3: 1}, 2, 1),     # right
    ("second_of_two", {1: 0, 2: 1, 3: 1}, 3, -1),   # left
    ("third_of_three", {1: 0, 2: 1, 3: 1, 4: 1}, 4, 2),
]


@pytest.mark.parametrize("case,follows,sysid,slots", SLOT_CASES, ids=[c[0] for c in SLOT_CASES])
def test_slot_bearing(case, follows, sysid, slots):
    order = tuple(follows)
    got = formation.slot_bearing(F, order, follows, sysid, follows[sysid])
    assert got == pytest.approx(F.psi_setpoint_rad + slots * F.slot_bearing_rad)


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
