"""Connect-time dialect check in lockstep (docs/dialect.md): LockstepSession, which the experiment
runs, flies a blimp only once its AUTOPILOT_VERSION shows our dialect, with GroundStation's own
check (groundstation/app.py DialectGate). The mismatch is a real firmware answer whose checksum a
pymavlink proxy alters in transit; that blimp gets no setpoint and no arm, and the same
INCOMPATIBLE alert says what to flash. The blimp that matches is armed and flown.
"""

from __future__ import annotations

import pytest

from groundstation.config import sitl_config
from groundstation.lockstep import LockstepSession
from groundstation.swarm import AlertKind
from sitl.world import World

from .conftest import Tap, needs_firmware
from .test_compat import CASES, altered, check_outcome

pytestmark = needs_firmware


@pytest.mark.parametrize("case,reported", CASES, ids=[c[0] for c in CASES])
def test_lockstep_never_flies_a_blimp_with_another_dialect(case, reported):
    with World(2, seed=3, scenario="line", cameras=False, radio="ideal") as world:
        session = LockstepSession(world, sitl_config(2))
        taps = {}
        for sysid, link in session.links.items():
            rewrite = altered(reported) if sysid == 2 and reported is not None else None
            link.transport = taps[sysid] = Tap(world.link(sysid), rewrite)
        session.run(4.0)
        alerts = [a for a in session.pipeline.alerts(session.now_s)
                  if a.kind is AlertKind.INCOMPATIBLE]
        if not check_outcome(session.compat, taps, alerts, reported):
            return
        session.arm_all(True)                          # an explicit arm is refused too
        session.hold_all()                             # and so is a HOLD
        world.step(0.5)
        session.tick()
        assert taps[2].sent.get("BLIMP_SETPOINT", 0) == 0
        assert taps[2].latest["BLIMP_STATE"].armed == 0


def test_a_blimp_is_armed_once_its_dialect_matches():
    # before its AUTOPILOT_VERSION comes, a blimp is not flown; the first control step asks
    with World(1, seed=3, scenario="line", cameras=False, radio="ideal") as world:
        session = LockstepSession(world, sitl_config(1))
        tap = Tap(world.link(1))
        session.links[1].transport = tap
        assert session.refused(1) and tap.sent == {}
        session.run(1.0)
        assert session.compat == {1: None}
        assert tap.latest["BLIMP_STATE"].armed == 1 and tap.sent["BLIMP_SETPOINT"] > 10
