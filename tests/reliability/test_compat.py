"""Connect-time dialect check, ground-station side (issue 10; docs/dialect.md): the real
GroundStation asks each simulated blimp (real firmware) for AUTOPILOT_VERSION and flies it only
when its dialect checksum matches ours. The mismatch is a real firmware answer whose checksum a
pymavlink proxy alters in transit; that blimp gets no setpoint and no arm, and an alert says
what to flash.
"""

from __future__ import annotations

import pytest

import mavlink_dialect
from groundstation.swarm import AlertKind
from sitl.world import World

from .conftest import lockstep_gs, needs_firmware

pytestmark = needs_firmware


def altered(checksum: bytes):
    """Proxy rewrite: AUTOPILOT_VERSION with flight_custom_version replaced."""
    def rewrite(msg):
        if msg.get_type() != "AUTOPILOT_VERSION":
            return None
        fields = {f: getattr(msg, f) for f in msg.get_fieldnames()}
        fields["flight_custom_version"] = list(checksum)
        return type(msg)(**fields)
    return rewrite


def _flipped() -> bytes:
    ours = mavlink_dialect.dialect_checksum()
    return ours[:-1] + bytes([ours[-1] ^ 1])


def check_outcome(compat: dict, taps: dict, alerts: list, reported: bytes | None) -> bool:
    """What a dialect check over blimps 1 (ours) and 2 (reporting `reported`, None: its real
    answer) must have done: both checked; blimp 1 flown and armed; blimp 2 the same when its
    answer is ours, else refused (the INCOMPATIBLE alert says what to flash; no setpoint, no
    arm). Returns True when blimp 2 was refused."""
    assert compat == {1: None, 2: compat[2]}
    assert taps[1].sent.get("BLIMP_SETPOINT", 0) > 20
    assert taps[1].latest["BLIMP_STATE"].armed == 1
    if reported is None:
        assert compat[2] is None
        assert taps[2].sent.get("BLIMP_SETPOINT", 0) > 20
        assert taps[2].latest["BLIMP_STATE"].armed == 1
        assert alerts == []
        return False
    # the proxy did alter the real answer the ground station saw
    assert bytes(taps[2].latest["AUTOPILOT_VERSION"].flight_custom_version) != reported
    text = compat[2]
    assert text == mavlink_dialect.dialect_mismatch(list(reported), 2)
    assert "make firmware" in text and "blimp-flash write" in text
    assert [(a.sysid, a.text) for a in alerts] == [(2, text)]
    # refused: the version request went out before the answer, nothing to fly it after
    assert taps[2].sent.get("COMMAND_LONG", 0) >= 1
    assert taps[2].sent.get("BLIMP_SETPOINT", 0) == 0
    assert taps[2].latest["BLIMP_STATE"].armed == 0
    return True


CASES = [
    # (case, what the proxy makes blimp 2 report; None: the firmware's own answer)
    ("match", None),
    ("one_bit_off", _flipped()),                      # the nearest possible other dialect
    ("predates_check", bytes(8)),                     # all zeros: an old or foreign firmware
    ("another_dialect", bytes.fromhex("0123456789abcdef")),
]


@pytest.mark.parametrize("case,reported", CASES, ids=[c[0] for c in CASES])
def test_blimp_with_another_dialect_is_never_flown(case, reported):
    with World(2, seed=3, scenario="line", cameras=False, radio="ideal") as world:
        rewrite = {2: altered(reported)} if reported is not None else {}
        session, taps = lockstep_gs(world, 2, rewrite)
        gs = session.gs
        session.run(4.0)
        alerts = [a for a in gs.pipeline.alerts(gs.now()) if a.kind is AlertKind.INCOMPATIBLE]
        if not check_outcome(gs.compat, taps, alerts, reported):
            return
        gs.shutdown()                                  # the HOLD at shutdown is refused too
        assert taps[2].sent.get("BLIMP_SETPOINT", 0) == 0
