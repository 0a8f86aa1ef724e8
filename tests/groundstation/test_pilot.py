"""Operator input (issue 5): the UI's ManualInput (dead-man) and the ScriptedPilot that flies the
leader in simulation like a person: reaction delay, bounded stick rates, the turn rule at the
chosen waypoints, and yawing the leader when the leader-selection error stands."""

from __future__ import annotations

import math

import pytest

from groundstation.pilot import (
    ManualInput,
    OperatorCommand,
    OperatorView,
    PilotParams,
    Pose,
    ScriptedPilot,
    StickScale,
    operator_setpoint,
)
from groundstation.swarm import Alert, AlertKind

ORDER = (1, 2, 3)


def view(t, pose, leader=1, poses=None, alerts=(), pending=0):
    return OperatorView(t, ORDER, leader, {leader: pose, **(poses or {})}, alerts, pending)


def test_manual_input_dead_man():
    ui = ManualInput(deadman_s=0.5)
    ui.set_sticks(0.0, forward=0.8, yaw=-0.3)
    assert ui.poll(view(0.3, Pose(0, 0, 1.2, 0))).command == OperatorCommand(0.8, 0.0, -0.3)
    # keys released or page hidden: no update for longer than the dead-man time -> zero
    assert ui.poll(view(0.6, Pose(0, 0, 1.2, 0))).command == OperatorCommand()


def test_manual_leader_request_is_one_shot():
    ui = ManualInput()
    ui.request_leader(3)
    assert ui.poll(view(0.0, Pose(0, 0, 1.2, 0))).leader_request == 3
    assert ui.poll(view(0.1, Pose(0, 0, 1.2, 0))).leader_request == 0


def test_operator_setpoint_scales_and_signs():
    sp = operator_setpoint(OperatorCommand(1.0, 0.5, -1.0), 4, StickScale(0.1, 0.2, 0.01))
    # up on the stick climbs: force_z < 0 in body FRD
    assert (sp.force_x_n, sp.force_z_n, sp.torque_z_nm) == pytest.approx((0.1, -0.1, -0.01))
    # out-of-range and NaN sticks are clamped, never passed on
    sp = operator_setpoint(OperatorCommand(5.0, math.nan, -3.0), 4, StickScale(0.1, 0.2, 0.01))
    assert (sp.force_x_n, sp.force_z_n, sp.torque_z_nm) == pytest.approx((0.1, 0.0, -0.01))


def test_reaction_delay_and_stick_rate():
    params = PilotParams(reaction_delay_s=0.4, stick_rate_per_s=2.0)
    pilot = ScriptedPilot([(0.0, 10.0)], params=params)  # the waypoint is due east: turn right
    yaws, dt = [], 0.05
    for k in range(40):
        out = pilot.poll(view(k * dt, Pose(0.0, 0.0, 1.2, 0.0)))
        yaws.append(out.command.yaw)
    first_move = next(k for k, y in enumerate(yaws) if y != 0.0)
    assert first_move * dt >= 0.4 - 1e-9                   # nothing before the reaction delay
    steps = [abs(b - a) for a, b in zip(yaws, yaws[1:], strict=False)]
    assert max(steps) <= 2.0 * dt + 1e-9                     # bounded stick rate
    assert yaws[-1] > 0.5                                    # a firm right turn in the end


@pytest.mark.parametrize("next_wp,new_leader", [
    # next waypoint to the left of the heading (north, then west): blimp i+1
    ((5.0, -5.0), 2),
    # to the right (north, then east): blimp i+2
    ((5.0, 5.0), 3),
])
def test_turn_rule_at_the_switch_waypoint(next_wp, new_leader):
    pilot = ScriptedPilot([(5.0, 0.0), next_wp], switch_at=(0,),
                          params=PilotParams(reaction_delay_s=0.0))
    out = pilot.poll(view(0.0, Pose(4.8, 0.0, 1.2, 0.0)))  # at waypoint 0, heading north
    assert out.leader_request == new_leader
    assert pilot.next_wp == 1


def test_pilot_yaws_the_leader_while_it_cannot_see_the_new_one():
    pilot = ScriptedPilot([(10.0, 0.0)], params=PilotParams(reaction_delay_s=0.0))
    error = Alert(AlertKind.LEADER_SELECTION, 1, "blimp 1 cannot see blimp 3: ...", 0.0)
    me, other = Pose(0.0, 0.0, 1.2, 0.0), Pose(0.0, -3.0, 1.2, 0.0)  # blimp 3 is to the west
    for k in range(20):
        out = pilot.poll(view(k * 0.05, me, poses={3: other}, alerts=(error,), pending=3))
    assert out.command.forward == 0.0 and out.command.yaw < -0.5  # rotating left, toward it


def test_the_turn_side_blimp_is_asked_for_from_what_the_pilot_sees():
    # blimp 2 flies on the right and blimp 3 on the left (not the paper's i+1 left, i+2 right):
    # at a right turn the pilot asks for the one on the right, blimp 2
    pilot = ScriptedPilot([(5.0, 0.0), (5.0, 5.0)], switch_at=(0,),
                          params=PilotParams(reaction_delay_s=0.0))
    poses = {2: Pose(3.0, 0.4, 1.2, 0.0), 3: Pose(3.0, -0.4, 1.2, 0.0)}
    v = OperatorView(0.0, ORDER, 1, {1: Pose(4.8, 0.0, 1.2, 0.0), **poses}, (), 0,
                     follows={1: 0, 2: 1, 3: 1})
    assert pilot.poll(v).leader_request == 2


@pytest.mark.parametrize("turning,yaws_by_hand", [(True, False), (False, True)])
def test_with_the_automatic_handover_the_pilot_leaves_the_yaw_to_the_ground_station(
        turning, yaws_by_hand):
    """While the ground station turns the old leader the pilot holds its sticks; where it
    cannot (the layout does not place the new leader) the pilot yaws by hand, the paper's
    way."""
    pilot = ScriptedPilot([(10.0, 0.0)], params=PilotParams(reaction_delay_s=0.0))
    error = Alert(AlertKind.LEADER_SELECTION, 1, "blimp 1 cannot see blimp 3: ...", 0.0)
    me, other = Pose(0.0, 0.0, 1.2, 0.0), Pose(0.0, -3.0, 1.2, 0.0)
    for k in range(20):
        out = pilot.poll(OperatorView(k * 0.05, ORDER, 1, {1: me, 3: other}, (error,), 3,
                                      auto_handover=True, handover_turning=turning))
    assert out.command.forward == 0.0
    assert (out.command.yaw < -0.5) is yaws_by_hand
    if not yaws_by_hand:
        assert out.command.yaw == 0.0
