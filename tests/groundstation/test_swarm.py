"""The leader switch of the paper as a state machine (table-driven, one comment per case):
the switch needs mutual visibility, else the leader-selection error; the blimp not involved
searches until it sees the new leader; lost-leader alerts; the turn rule; the switch assistant;
the BLIMP_SWARM_ROLE content, packed by the real dialect."""

from __future__ import annotations

import math

import pytest

from groundstation.events import (
    AlertCleared,
    AlertRaised,
    Rebooted,
    Regrouped,
    Retargeted,
    SearchEnded,
    SearchStarted,
    SwitchCancelled,
    Switched,
    SwitchRefused,
    SwitchRequested,
)
from groundstation.swarm import (
    AlertKind,
    Phase,
    Role,
    Side,
    Swarm,
    SwitchAssistant,
    side_of,
    turn_choice,
    turn_rule,
)

ORDER = (1, 2, 3)
ALL = {(a, b) for a in ORDER for b in ORDER if a != b}


def sees_from(pairs):
    return lambda o, t: (o, t) in pairs


def steady(pairs=ALL, leader=1) -> Swarm:
    s = Swarm(ORDER, leader, search_timeout_s=5.0)
    s.tick(0.0, sees_from(pairs))
    return s


def roles(s: Swarm) -> dict:
    return {k: (s.role(k).name, s.follows(k)) for k in s.s.order}


SWITCH_CASES = [
    # (name, who sees whom at the tick after the request, request, roles after, action, error)
    # both see each other and the third sees the new leader: all follow blimp 2 at once
    ("mutual_and_third_sees", ALL, 2,
     {1: ("FOLLOWER", 2), 2: ("LEADER", 0), 3: ("FOLLOWER", 2)}, "switch", None),
    # mutual visibility but the third blimp cannot see blimp 2: it searches for it
    ("third_must_search", ALL - {(3, 2)}, 2,
     {1: ("FOLLOWER", 2), 2: ("LEADER", 0), 3: ("SEARCHING", 2)}, "switch", None),
    # the leader cannot see blimp 3: the paper's leader-selection error, no switch
    ("leader_blind", ALL - {(1, 3)}, 3,
     {1: ("LEADER", 0), 2: ("FOLLOWER", 1), 3: ("FOLLOWER", 1)}, "error_leader_blind",
     "blimp 1 cannot see blimp 3: yaw the leader to bring it into view"),
    # the new leader cannot see the current one: no switch either
    ("new_blind", ALL - {(3, 1)}, 3,
     {1: ("LEADER", 0), 2: ("FOLLOWER", 1), 3: ("SEARCHING", 1)}, "error_new_blind",
     "blimp 3 cannot see blimp 1"),
    # asking for the current leader changes nothing
    ("same_leader", ALL, 1,
     {1: ("LEADER", 0), 2: ("FOLLOWER", 1), 3: ("FOLLOWER", 1)}, "nothing", None),
]


@pytest.mark.parametrize("name,pairs,new,after,action,error", SWITCH_CASES,
                         ids=[c[0] for c in SWITCH_CASES])
def test_switch_table(name, pairs, new, after, action, error):
    s = steady()
    s.request_switch(new, 1.0)
    assert s.tick(1.1, sees_from(pairs)) == action
    assert roles(s) == after
    texts = [a.text for a in s.alerts() if a.kind is AlertKind.LEADER_SELECTION]
    if error is None:
        assert texts == []
    else:
        assert len(texts) == 1 and texts[0].startswith(error)
    assert s.s.epoch == (1 if action == "switch" else 0)


def test_error_clears_itself_when_the_operator_yaws_the_leader_into_view():
    s = steady()
    s.request_switch(3, 1.0)
    blind = ALL - {(1, 3)}
    for k in range(5):  # the operator is still yawing
        s.tick(1.1 + 0.1 * k, sees_from(blind))
    assert s.pending == 3 and s.s.phase is Phase.PENDING
    assert s.alerts()[0].since_s == pytest.approx(1.1)  # one alert, raised once
    # blimp 3 comes into the leader's view: the switch happens and the error is gone
    assert s.tick(2.0, sees_from(ALL)) == "switch"
    assert s.leader == 3 and s.pending == 0 and s.alerts() == []


def test_search_path_third_blimp_finds_the_new_leader():
    s = steady()
    s.request_switch(2, 1.0)
    no_32 = ALL - {(3, 2)}
    s.tick(1.1, sees_from(no_32))
    assert s.role(3) is Role.SEARCHING
    for k in range(10):  # rotating, not yet in view
        s.tick(1.2 + 0.1 * k, sees_from(no_32))
        assert s.role(3) is Role.SEARCHING
    s.tick(2.5, sees_from(ALL))  # blimp 2 enters its field of view: it follows at once
    assert (s.role(3), s.follows(3)) == (Role.FOLLOWER, 2)


def test_search_timeout_raises_lost_leader_and_finding_clears_it():
    s = steady()
    lost = ALL - {(2, 1)}
    s.tick(1.0, sees_from(lost))           # blimp 2 loses the leader: searches
    assert s.role(2) is Role.SEARCHING
    s.tick(5.9, sees_from(lost))
    assert [a.kind for a in s.alerts()] == []
    s.tick(6.1, sees_from(lost))           # past the 5 s timeout: the alert
    (alert,) = s.alerts()
    assert alert.kind is AlertKind.LOST_LEADER and alert.sysid == 2
    assert s.role(2) is Role.SEARCHING     # and it keeps searching
    s.tick(7.0, sees_from(ALL))
    assert s.role(2) is Role.FOLLOWER and s.alerts() == []


def test_bridged_track_keeps_following_through_a_dropout():
    s = steady()
    # blimp 2 has no fresh detection of 1, but its Kalman track still holds
    s.tick(1.0, sees_from(ALL - {(2, 1)}), tracks=sees_from(ALL))
    assert s.role(2) is Role.FOLLOWER


EVENT_CASES = [
    # (name, events after a pending request for blimp 3, phase after, pending after)
    # the operator cancels: back to steady, error gone
    ("cancel", [("cancel",)], Phase.STEADY, 0),
    # the operator picks the current leader again: same as cancel
    ("pick_current", [("request", 1)], Phase.STEADY, 0),
    # a second request replaces the first
    ("replace", [("request", 2)], Phase.PENDING, 2),
    # a blimp that is not in the swarm is refused and the pending request stays
    ("unknown", [("request", 9)], Phase.PENDING, 3),
]


@pytest.mark.parametrize("name,events,phase,pending", EVENT_CASES, ids=[c[0] for c in EVENT_CASES])
def test_request_and_cancel_table(name, events, phase, pending):
    s = steady()
    s.request_switch(3, 1.0)
    s.tick(1.1, sees_from(ALL - {(1, 3)}))
    for ev in events:
        if ev[0] == "cancel":
            s.cancel_switch(1.2)
        else:
            s.request_switch(ev[1], 1.2)
    assert (s.s.phase, s.pending) == (phase, pending)
    if name == "unknown":
        assert any(a.kind is AlertKind.SWITCH_REFUSED for a in s.alerts())
    if phase is Phase.STEADY:
        assert not any(a.kind is AlertKind.LEADER_SELECTION for a in s.alerts())


TURN_CASES = [
    # (order, leader, side, new leader): the paper: left -> i+1, right -> i+2 (modulo)
    ((1, 2, 3), 1, Side.LEFT, 2),
    ((1, 2, 3), 1, Side.RIGHT, 3),
    ((1, 2, 3), 3, Side.LEFT, 1),
    ((1, 2, 3), 2, Side.RIGHT, 1),
    ((4, 7, 9, 5), 9, Side.RIGHT, 4),
]


@pytest.mark.parametrize("order,leader,side,new", TURN_CASES)
def test_turn_rule(order, leader, side, new):
    assert turn_rule(order, leader, side) == new


SIDE_CASES = [
    # (heading [rad], from, to, side) in NED: yaw 0 = north, east is to the right
    (0.0, (0.0, 0.0), (5.0, 3.0), Side.RIGHT),
    (0.0, (0.0, 0.0), (5.0, -3.0), Side.LEFT),
    (math.pi / 2, (0.0, 0.0), (2.0, 5.0), Side.LEFT),    # heading east, next point north
    (math.pi / 2, (0.0, 0.0), (-2.0, 5.0), Side.RIGHT),  # heading east, next point south
]


@pytest.mark.parametrize("heading,a,b,side", SIDE_CASES)
def test_side_of_next_waypoint(heading, a, b, side):
    assert side_of(heading, a, b) is side


def test_assistant_proposes_on_a_sustained_sharp_turn():
    a = SwitchAssistant(turn_rate_rad_s=0.35, command_fraction=0.6, hold_s=1.0)
    # a gentle right turn: nothing
    assert a.update(0.0, ORDER, 1, 0.3, 0.1) is None
    # a sharp right stick, held: after 1 s the turn rule's right choice (i+2)
    assert a.update(1.0, ORDER, 1, 0.9) is None
    assert a.update(1.5, ORDER, 1, 0.9) is None
    p = a.update(2.0, ORDER, 1, 0.9)
    assert p is not None and p.new_leader == 3 and p.side is Side.RIGHT
    # ignoring it keeps the assistant quiet for its cooldown
    a.ignore(2.1)
    assert a.update(3.5, ORDER, 1, 0.9) is None
    # a sharp left turn by measured yaw rate: i+1
    b = SwitchAssistant(hold_s=0.5)
    b.update(0.0, ORDER, 2, 0.0, -0.5)
    assert b.update(0.6, ORDER, 2, 0.0, -0.5).new_leader == 3


def test_assistant_proposes_the_turn_side_follower_from_the_layout():
    # blimp 2 flies on the leader's right (the layout's y > 0): a sharp right turn proposes it,
    # not the paper's i+2
    a = SwitchAssistant(hold_s=0.5)
    follows, lateral = {1: 0, 2: 1, 3: 1}, {1: 0.0, 2: 0.4, 3: -0.4}
    a.update(0.0, ORDER, 1, 0.9, None, follows, lateral)
    assert a.update(0.6, ORDER, 1, 0.9, None, follows, lateral).new_leader == 2


def test_role_message_packs_with_the_dialect(dialect):
    s = steady()
    s.request_switch(2, 1.0)
    s.tick(1.1, sees_from(ALL - {(3, 2)}))
    fields = s.role_message(1234)
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    buf = dialect.MAVLink_blimp_swarm_role_message(**fields).pack(mav)
    (msg,) = dialect.MAVLink(None).parse_buffer(buf)
    assert msg.leader_sysid == 2 and msg.epoch == 1 and msg.count == 3
    assert list(msg.sysid[:3]) == [1, 2, 3]
    assert list(msg.role[:3]) == [dialect.BLIMP_ROLE_FOLLOWER, dialect.BLIMP_ROLE_LEADER,
                                  dialect.BLIMP_ROLE_SEARCHING]
    assert list(msg.follows[:3]) == [2, 0, 2]


EVENT_CASES = [
    # (case, what happens after a steady start at t=0, the events it emits, in order)
    # a switch with mutual visibility: asked, then done (epoch 1); 3 cannot see 2, so it searches
    ("switch", lambda s: (s.request_switch(2, 1.0, "operator"),
                          s.tick(1.5, sees_from(ALL - {(3, 2)}))),
     [SwitchRequested(1.0, 2, "operator"), Switched(1.5, 1, 2, 1)]),
    # a request naming no blimp of the swarm: refused, and the alert raised
    ("refused", lambda s: s.request_switch(7, 1.0),
     [SwitchRefused(1.0, 7, "blimp 7 is not in the swarm"),
      AlertRaised(1.0, 7, AlertKind.SWITCH_REFUSED, "blimp 7 is not in the swarm")]),
    # a blind leader: asked, the selection error raised; cancelled: the error cleared
    ("cancelled", lambda s: (s.request_switch(3, 1.0), s.tick(1.1, sees_from(ALL - {(1, 3)})),
                             s.cancel_switch(2.0)),
     [SwitchRequested(1.0, 3, "operator"),
      AlertRaised(1.1, 1, AlertKind.LEADER_SELECTION,
                  "blimp 1 cannot see blimp 3: yaw the leader to bring it into view"),
      SwitchCancelled(2.0, 3),
      AlertCleared(2.0, 1, AlertKind.LEADER_SELECTION,
                   "blimp 1 cannot see blimp 3: yaw the leader to bring it into view")]),
    # a follower loses its leader and finds it again
    ("search", lambda s: (s.tick(1.0, sees_from(ALL - {(2, 1)})), s.tick(2.0, sees_from(ALL))),
     [SearchStarted(1.0, 2, 1), SearchEnded(2.0, 2, 1)]),
    # a follower restarts in flight: it searches for its leader (REBOOTED raised), finds it
    ("reboot", lambda s: (s.rejoin(3, 1.0), s.tick(1.5, sees_from(ALL))),
     [AlertRaised(1.0, 3, AlertKind.REBOOTED,
                  "blimp 3 rebooted in flight: rejoining as a follower"),
      Rebooted(1.0, 3, 1),
      AlertCleared(1.5, 3, AlertKind.REBOOTED,
                   "blimp 3 rebooted in flight: rejoining as a follower"),
      SearchEnded(1.5, 3, 1)]),
]


@pytest.mark.parametrize("case,happens,events", EVENT_CASES, ids=[c[0] for c in EVENT_CASES])
def test_the_swarm_emits_typed_events(case, happens, events):
    s = steady()
    start = s.events.count
    happens(s)
    assert [e for _, e in s.events.since(start)] == events


def test_the_log_is_the_rendering_of_the_events():
    s = steady()
    s.request_switch(2, 1.0, "assistant")
    s.tick(1.25, sees_from(ALL - {(3, 2)}))
    s.tick(2.5, sees_from(ALL))
    # alerts and refusals are not log lines; switches and searches are, with their times
    assert s.log_lines()[-3:] == ["1.00 switch to 2 asked (assistant)",
                                  "1.25 leader 1 -> 2 (epoch 1)",
                                  "2.50 blimp 3 sees blimp 2: following"]


# -- the handover (docs/groundstation.md "The handover") -------------------------------------

def test_a_pending_switch_times_out_and_the_old_leader_keeps_the_lead():
    s = Swarm(ORDER, 1, search_timeout_s=5.0, switch_timeout_s=10.0)
    s.tick(0.0, sees_from(ALL))
    blind = ALL - {(1, 3)}
    s.request_switch(3, 1.0)
    s.request_switch(3, 5.0)               # asked again: the clock does not restart
    assert s.tick(10.9, sees_from(blind)) == "error_leader_blind"
    assert s.tick(11.0, sees_from(blind)) == "time_out"
    assert s.leader == 1 and s.pending == 0 and s.s.phase is Phase.STEADY
    (alert,) = s.alerts()
    assert alert.kind is AlertKind.SWITCH_TIMED_OUT and alert.sysid == 3
    assert "given up after 10 s" in alert.text and "blimp 1 keeps the lead" in alert.text
    assert any(isinstance(e, SwitchCancelled) for e in s.events)
    # a later request clears it, and can switch
    s.request_switch(3, 12.0)
    assert [a.kind for a in s.alerts()] == []
    assert s.tick(12.1, sees_from(ALL)) == "switch" and s.leader == 3


def test_without_a_timeout_a_pending_switch_waits():
    s = steady()
    s.request_switch(3, 1.0)
    assert s.tick(1000.0, sees_from(ALL - {(1, 3)})) == "error_leader_blind"
    assert s.pending == 3


def keeping() -> Swarm:
    s = Swarm(ORDER, 1, search_timeout_s=5.0, keep_tracks=True)
    s.tick(0.0, sees_from(ALL))
    return s


def test_keep_tracks_the_third_blimp_follows_the_old_leader_instead_of_searching():
    s = keeping()
    s.request_switch(2, 1.0)
    no_32 = ALL - {(3, 2)}
    assert s.tick(1.1, sees_from(no_32)) == "switch"
    assert roles(s) == {1: ("FOLLOWER", 2), 2: ("LEADER", 0), 3: ("FOLLOWER", 1)}
    assert s.role_message(0)["follows"][:3] == [2, 0, 1]
    # it re-joins the leader once it holds a track of it, and says so
    s.tick(1.5, sees_from(ALL))
    assert roles(s)[3] == ("FOLLOWER", 2)
    (ev,) = [e for e in s.events if isinstance(e, Regrouped)]
    assert (ev.blimp, ev.was_following, ev.target) == (3, 1, 2)


def test_keep_tracks_needs_a_valid_track_else_the_third_blimp_searches():
    s = keeping()
    s.request_switch(2, 1.0)
    both_blind = ALL - {(3, 2), (3, 1)}
    s.tick(1.1, sees_from(both_blind))
    assert roles(s)[3] == ("SEARCHING", 2)


def test_keep_tracks_joins_only_where_joins_allows():
    s = keeping()
    s.request_switch(2, 1.0)
    no_32 = ALL - {(3, 2)}
    s.tick(1.1, sees_from(no_32))
    s.tick(1.5, sees_from(ALL), joins=lambda o, t: False)   # e.g. the leader too near
    assert roles(s)[3] == ("FOLLOWER", 1)
    assert [k for k in ORDER if s.regroups(k)] == [3]      # kept on the old leader
    s.tick(1.6, sees_from(ALL), joins=lambda o, t: True)
    assert roles(s)[3] == ("FOLLOWER", 2)
    assert not any(s.regroups(k) for k in ORDER)


def test_a_blimp_the_follow_tree_placed_is_not_regrouping():
    order = (1, 2, 3, 4)
    s = Swarm(order, 1, search_timeout_s=5.0)
    s.tick(0.0, sees_from({(a, b) for a in order for b in order if a != b}))
    s.retarget(4, 2, 0.5)
    assert s.follows(4) == 2 and not s.regroups(4)


def test_keep_tracks_a_rebooted_leader_is_not_followed():
    s = keeping()
    s.rejoin(1, 2.0, sees_from(ALL))          # the leader rebooted: the lead passes to 2
    assert s.leader == 2
    assert roles(s)[3] == ("SEARCHING", 2)      # not left following the rebooted blimp


@pytest.mark.parametrize("follows,lateral,side,new", [
    # the paper's triangle (2 on the left, 3 on the right): the paper's rule
    ({2: 1, 3: 1}, {2: -0.4, 3: 0.4}, Side.RIGHT, 3),
    ({2: 1, 3: 1}, {2: -0.4, 3: 0.4}, Side.LEFT, 2),
    # the followers took the other sides: the one on the turn side
    ({2: 1, 3: 1}, {2: 0.4, 3: -0.4}, Side.RIGHT, 2),
    # nothing known of the places: the paper's rule
    ({2: 1, 3: 1}, None, Side.RIGHT, 3),
    # blimp 3 follows blimp 2 (a tree): only 2 can see the leader, so only 2 can take over
    ({2: 1, 3: 2}, {2: -0.4, 3: 0.4}, Side.RIGHT, 2),
    ({2: 1, 3: 2}, None, Side.RIGHT, 2),
])
def test_turn_choice(follows, lateral, side, new):
    assert turn_choice(ORDER, 1, side, follows, lateral) == new


def test_retarget_follows_the_planned_blimp_and_says_so():
    order = (1, 2, 3, 4)
    s = Swarm(order, 1, search_timeout_s=5.0)
    every = {(a, b) for a in order for b in order if a != b}
    s.tick(0.0, sees_from(every))
    s.retarget(4, 2, 0.5)
    s.tick(0.55, sees_from(every))
    assert roles(s)[4] == ("FOLLOWER", 2)
    assert s.role_message(0)["follows"][:4] == [0, 1, 1, 2]     # BLIMP_SWARM_ROLE says so
    (ev,) = [e for e in s.events if isinstance(e, Retargeted)]
    assert (ev.blimp, ev.was_following, ev.target) == (4, 1, 2)
    # a target it does not see: it searches for it (its role follows at the tick)
    s.tick(0.6, sees_from(every - {(4, 2)}))
    assert roles(s)[4] == ("SEARCHING", 2)
    s.retarget(4, 2, 0.7)                                   # unchanged: no second event
    assert len([e for e in s.events if isinstance(e, Retargeted)]) == 1


@pytest.mark.parametrize("sysid,target", [(1, 2), (2, 2), (2, 9)])
def test_retarget_refuses_the_leader_itself_and_strangers(sysid, target):
    s = Swarm((1, 2, 3), 1)
    with pytest.raises(ValueError):
        s.retarget(sysid, target, 0.0)
