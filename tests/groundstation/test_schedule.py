"""The ground station's one schedule (GroundStation.tick) with real firmware in lockstep: every
operator command goes through the operator input and reaches the blimps at the next control
step, the emergency stop is a forced disarm repeated at ESTOP_REPEATS_S, a disarm ends `--arm`,
and the swarm-side commands (cancel, ignore) reach the swarm and the assistant."""

from __future__ import annotations

import pytest

import mavlink_dialect
from groundstation.app import ESTOP_REPEATS_S, FORCE_DISARM
from groundstation.config import sitl_config
from groundstation.pilot import ManualInput
from sitl.lockstep import LockstepSession, PipeTransport
from tests.sitl.conftest import needs_firmware

D = mavlink_dialect.load()


class Uplink(PipeTransport):
    """A World pipe that keeps every ARM_DISARM command sent, with the World's time."""

    def __init__(self, pipe, world):
        super().__init__(pipe)
        self.world = world
        self.parser = D.MAVLink(None)
        self.arms: list[tuple[float, float, float]] = []   # (t_s, param1, param2)

    def write(self, buf: bytes) -> int:
        for m in self.parser.parse_buffer(bytes(buf)) or []:
            if m.get_type() == "COMMAND_LONG" and m.command == D.MAV_CMD_COMPONENT_ARM_DISARM:
                self.arms.append((self.world.time_us * 1e-6, m.param1, m.param2))
        return super().write(buf)


def flight(world):
    taps = {}

    def tap(pipe, sysid):
        taps[sysid] = Uplink(pipe, world)
        return taps[sysid]

    op = ManualInput()
    session = LockstepSession(world, sitl_config(2), op, transport=tap, cameras=False, arm=True)
    return session, op, taps


@needs_firmware
def test_emergency_stop_is_a_forced_disarm_repeated_and_ends_auto_arm():
    from sitl.world import World

    with World(2, seed=4, scenario="line", cameras=False, radio="ideal") as world:
        session, op, taps = flight(world)
        session.run(2.0)
        assert all(session.pipeline.status[k].telemetry.armed for k in (1, 2))
        t_press = session.now_s
        op.emergency_stop()
        session.run(1.0)
        states = {k: session.pipeline.status[k].telemetry for k in (1, 2)}
        session.run(5.0)                          # past the arm window: never armed again
        late = {k: session.pipeline.status[k].telemetry for k in (1, 2)}
    step = session.gs.control_period_s
    for k in (1, 2):
        disarms = [(t - t_press, p2) for t, p1, p2 in taps[k].arms if p1 == 0.0]
        # the first at the next control step, then again at each repeat, all forced
        assert [round(t - disarms[0][0], 2) for t, _ in disarms] == list(ESTOP_REPEATS_S)
        assert 0.0 < disarms[0][0] <= step + 0.011 and all(p2 == FORCE_DISARM
                                                             for _, p2 in disarms)
        assert not [a for a in taps[k].arms if a[0] > t_press and a[1] == 1.0]
        assert not states[k].armed and not late[k].armed


@needs_firmware
def test_arm_and_disarm_one_blimp_through_the_operator_input():
    from sitl.world import World

    with World(2, seed=4, scenario="line", cameras=False, radio="ideal") as world:
        session, op, taps = flight(world)
        session.run(2.0)
        op.arm(2, False)
        session.run(0.5)
        off = {k: session.pipeline.status[k].telemetry.armed for k in (1, 2)}
        op.arm(2, True)
        session.run(0.5)
        on = session.pipeline.status[2].telemetry.armed
    assert off == {1: True, 2: False} and on
    assert [p2 for _, p1, p2 in taps[2].arms if p1 == 0.0] == [0.0]    # not forced


def test_cancel_and_ignore_reach_the_swarm_and_the_assistant():
    from groundstation.app import Pipeline
    from groundstation.pilot import OperatorView

    pipe = Pipeline(sitl_config(3))
    op = ManualInput()
    view = OperatorView(0.0, (1, 2, 3), 1)
    op.request_leader(3)
    pipe.step(0.0, op.poll(view))
    assert pipe.swarm.pending == 3
    op.cancel_switch()
    op.ignore_proposal()
    out = op.poll(view)
    assert out.cancel_switch and out.ignore_proposal
    pipe.step(0.05, out)
    assert pipe.swarm.pending == 0 and pipe.assistant.quiet_until == pytest.approx(
        0.05 + pipe.assistant.cooldown_s)
    assert not op.poll(view).cancel_switch              # one-shot
