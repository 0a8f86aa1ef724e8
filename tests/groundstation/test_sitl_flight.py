"""End to end in SITL (issue 5, "Tests"): the simulator's World with the real firmware in the
loop, stepped in lockstep with the ground station's own Pipeline and Link classes. The scripted
pilot flies the leader straight and through gentle turns for 60 s; two followers fly by camera
alone. Bar: every follower keeps its leader in sight the whole time (once it has found it: they
start outside its field of view and search), and the distance error RMS is under 0.25 m."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.config import Formation, sitl_config
from groundstation.swarm import Role
from tests.conftest import sitl_missing

MISSING = sitl_missing("sitl.world")

# A racetrack in the 12 m x 8 m room: straight legs joined by gentle, rounded turns.
COURSE = [(9.0, 4.0), (10.0, 5.0), (9.0, 6.5), (4.0, 6.5), (3.0, 5.0), (4.0, 3.5), (9.0, 3.5)]


@pytest.fixture(scope="module")
def racetrack():
    """60 s round the racetrack, seed 1: (samples, collisions, the config)."""
    from groundstation.pilot import PilotParams, ScriptedPilot
    from sitl.lockstep import LockstepSession
    from sitl.world import World

    cfg = sitl_config(3, tinted=True)
    pilot = ScriptedPilot(COURSE * 3, params=PilotParams(cruise=0.35))
    with World(3, seed=1, scenario="triangle", livery="tinted") as world:
        session = LockstepSession(world, cfg, pilot)
        session.run(60.0)
        samples = session.samples
        collisions = list(world.collisions)
    found = next(s.t_s for s in samples if all(s.roles[k] == Role.FOLLOWER for k in (2, 3)))
    return samples, collisions, cfg, found


@pytest.mark.slow
@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
def test_two_followers_find_and_follow_the_leader_for_60_s(racetrack):
    from sitl.lockstep import distance_error_rms

    samples, _, cfg, found = racetrack
    leg = [s.positions[1] for s in samples]
    travelled = sum(math.dist(a[:2], b[:2]) for a, b in zip(leg, leg[1:], strict=False))
    assert travelled > 8.0  # the leader really flew
    # both start outside the leader's view and search; each finds it within 10 s
    assert found < 10.0
    after = [s for s in samples if s.t_s >= found]
    rms = distance_error_rms(after, cfg.formation.d_setpoint_m, after_s=found + 5.0)
    assert rms < 0.25, rms
    # whatever happens on the way, both end the flight following blimp 1 on a valid track
    assert all(samples[-1].roles[k] == Role.FOLLOWER and samples[-1].valid[k]
               and samples[-1].follows[k] == 1 for k in (2, 3))


@pytest.mark.slow
@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
def test_two_followers_keep_the_leader_in_sight_the_whole_time(racetrack):
    """The issue's bar: from the moment both have found it, every follower keeps its leader
    (role, and a valid camera track) the whole time, and nobody touches anybody. It needs the
    range gate (Formation.range_sigma_max_m): without it, at the first corner the leader's
    image touches blimp 2's frame border (bearing only), the track's distance drifts (1.71 m
    estimated vs 1.13 m true at 15.0 s, seed 1), blimp 2 closes in and loses the leader for
    2.15 s; over seeds 1-20, 10 flights kept sight, 7 lost it ~2 s, 3 ~10 s with contacts.
    With the gate: 20 of 20 keep sight, no contact."""
    samples, collisions, _, found = racetrack
    lost = [(s.t_s, k) for s in samples if s.t_s >= found for k in (2, 3)
            if s.roles[k] != Role.FOLLOWER or not s.valid[k] or s.follows[k] != 1]
    assert lost == []
    assert [c for c in collisions if c.other.startswith("blimp")] == []


@pytest.mark.slow
@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
@pytest.mark.parametrize("handover", ["operator", "auto"])
def test_leader_switch_at_a_sharp_turn_in_closed_loop(handover):
    """The paper's switch, flown ("operator"): at waypoint j the next one is 90 deg to the
    right, so the pilot asks for blimp i+2 (3, on the right); the leader cannot see blimp 3 (it
    is behind): the error stands while the pilot yaws the leader; then the switch; blimp 1
    follows 3 at once, blimp 2 searches for 3 and follows it. With the automatic handover the
    ground station turns the leader (the pilot's yaw stick stays off while the switch is
    pending) and blimp 2 keeps following blimp 1 through the switch, then turns straight to
    blimp 3 where the swarm layout places it (a short directed search, no scan)."""
    from groundstation.pilot import PilotParams, ScriptedPilot
    from groundstation.swarm import AlertKind
    from sitl.lockstep import LockstepSession
    from sitl.world import World

    auto = handover == "auto"
    # (the handover at the airframe's whole yaw torque: the swarm file's number reaches it)
    cfg = sitl_config(3, tinted=True, formation=Formation(handover=handover,
                                                          handover_keep_tracks=auto,
                                                          handover_torque_nm=0.018))
    # the automatic handover needs the layout to place the new leader: the pilot holds for
    # the start-up look-round first (without it the layout never places blimp 3, nothing
    # turns the leader and the pilot yaws it by hand, the paper's way)
    pilot = ScriptedPilot([(9.5, 4.0), (9.5, 6.5), (5.0, 6.5)], switch_at=(0,),
                          params=PilotParams(cruise=0.35, start_hold_s=12.0 if auto else 0.0))
    with World(3, seed=1, scenario="triangle", livery="tinted") as world:
        session = LockstepSession(world, cfg, pilot)
        errors, yaw_while_pending, turned, torques = [], [], [], []
        session.samplers.append(lambda now, poses: (
            yaw_while_pending.append(abs(session.pipeline.last_command.yaw))
            if session.pipeline.swarm.pending else None,
            turned.append(session.pipeline.handover_turning),
            torques.append(abs(session.setpoints[1].torque_z_nm))
            if session.pipeline.status[1].slot_mode == "handover" else None))
        for _ in range(64 if auto else 40):
            session.run(0.5)
            errors += [a.text for a in session.pipeline.swarm.alerts()
                       if a.kind is AlertKind.LEADER_SELECTION]
        samples = session.samples
    assert [(r[1], r[2].value) for r in pilot.requests] == [(3, "right")]
    assert errors and errors[0].startswith("blimp 1 cannot see blimp 3")
    switched = next(s.t_s for s in samples if s.leader == 3)
    after = [s for s in samples if s.t_s >= switched]
    assert all(s.leader == 3 for s in after)
    assert session.pipeline.swarm.alerts() == []          # the error cleared itself
    assert after[0].roles[1] == Role.FOLLOWER and after[0].follows[1] == 3
    roles_of_2 = [s.roles[2] for s in after]
    assert roles_of_2[-1] == Role.FOLLOWER
    end = samples[-1]
    assert all(end.valid.values())
    if auto:
        assert any(turned)                                # the ground station turned it
        # at [formation] handover_torque_nm at full stick, beyond the operator stick's
        assert max(torques) == pytest.approx(cfg.formation.handover_torque_nm)
        assert max(torques) > session.pipeline.scale.torque_z_max_nm
        # the pilot's stick decays at its slew rate after the request, then stays off
        assert yaw_while_pending and max(yaw_while_pending[10:]) == 0.0
        # blimp 2 keeps following blimp 1 through the switch, then regroups on blimp 3 where
        # the layout places it: a directed turn, never a scan (each search under 2 s, the
        # experiment's gap tolerance)
        assert after[0].follows[2] == 1 and after[0].roles[2] == Role.FOLLOWER
        searching = [s.t_s for s in after if s.roles[2] == Role.SEARCHING]
        spans = np.split(np.asarray(searching), np.where(np.diff(searching) > 0.06)[0] + 1)
        assert searching and max(span[-1] - span[0] for span in spans) < 2.0
        assert end.follows == {1: 3, 2: 3, 3: 0}
    else:
        assert not any(turned) and max(yaw_while_pending) > 0.5   # the pilot yawed it
        assert Role.SEARCHING in roles_of_2                # the blimp not involved scans...
        assert end.follows == {1: 3, 2: 3, 3: 0}           # ...until it follows the new leader


@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
def test_lockstep_flight_is_deterministic():
    """DESIGN.md contract 5 through the ground station: the same seed gives the same flight
    (nothing in the Pipeline or the Links reads a wall clock)."""
    from groundstation.pilot import PilotParams, ScriptedPilot
    from sitl.lockstep import LockstepSession
    from sitl.world import World

    def flight():
        with World(3, seed=4, scenario="triangle", livery="tinted") as world:
            session = LockstepSession(world, sitl_config(3, tinted=True),
                                      ScriptedPilot(COURSE, params=PilotParams(cruise=0.35)))
            session.run(8.0)
            return [repr((s.t_s, s.roles, s.estimated_m, s.positions)) for s in session.samples]

    first, second = flight(), flight()  # repr: NaN (no estimate yet) compares unequal to itself
    assert len(first) == 161 and first == second  # 20 Hz control from t = 0.01 s to 8 s


SIGNING_CASES = [
    # (what, the ground station's key, expected (mode, armed) of blimp 1 and blimp 2)
    # the swarm's key: armed, the leader in OPERATOR, the follower in FOLLOWER
    ("right_key", bytes(range(1, 33)), {1: (1, True), 2: (2, True)}),
    # no key: unsigned commands are refused; the blimps stay disarmed, holding
    ("unsigned", None, {1: (0, False), 2: (0, False)}),
    # another key: refused both ways (its telemetry fails our signature check too)
    ("wrong_key", bytes(32), {1: None, 2: None}),
]


@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
@pytest.mark.parametrize("what,key,expected", SIGNING_CASES, ids=[c[0] for c in SIGNING_CASES])
def test_signed_swarm_obeys_only_its_key(dialect, what, key, expected):
    """DESIGN.md contract 6 with the real firmware: each blimp is keyed over its wired port
    (SETUP_SIGNING), then the ground station flies it over the radio."""
    import time
    from dataclasses import replace

    from groundstation.pilot import ManualInput
    from sitl.lockstep import LockstepSession
    from sitl.world import World

    swarm_key = bytes(range(1, 33))
    with World(2, seed=1, scenario="line", livery="tinted") as world:
        for k in (1, 2):
            mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
            stamp = int((time.time() - 1420070400) * 100_000)
            world.wired(k).write(dialect.MAVLink_setup_signing_message(
                k, 1, list(swarm_key), stamp).pack(mav))
        world.step(0.2)
        cfg = replace(sitl_config(2, tinted=True), signing_key=key)
        session = LockstepSession(world, cfg, ManualInput())
        session.run(4.0)
    got = {}
    for k in (1, 2):
        tel = session.pipeline.status[k].telemetry
        got[k] = None if tel is None else (tel.mode, tel.armed)
    assert got == expected
