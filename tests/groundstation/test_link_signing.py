"""The ground station's signed link against the real firmware (issue 19, hole 1): a frame with a
bad signature must leave the link's signing streams as they were. pymavlink 2.4.50 stores a
stream's timestamp before it checks the signature, so one forged HEARTBEAT with the blimp's system
id and link id and a timestamp 10 years ahead made every genuine frame after it an "old
timestamp". The blimp is the SITL firmware, keyed over its wired port; pymavlink forges."""

from __future__ import annotations

import pytest

import mavlink_dialect
from groundstation.keys import signing_timestamp
from groundstation.link import Link
from sitl.lockstep import PipeTransport
from sitl.world import World
from tests.sitl.conftest import needs_firmware

KEY, WRONG_KEY = bytes(range(32)), bytes(range(50, 82))
TEN_YEARS_TS = 10 * 365 * 24 * 3600 * 100_000     # [10 us]


def key_over_wire(world, key: bytes) -> None:
    """SETUP_SIGNING over blimp 1's wired port, as `blimp-gs keys install` sends it."""
    d = mavlink_dialect.load()
    mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
    world.wired(1).write(d.MAVLink_setup_signing_message(1, 1, list(key),
                                                         signing_timestamp()).pack(mav))
    world.step(0.2)
    world.wired(1).read()


def states(link, world, seconds: float) -> int:
    """BLIMP_STATE frames the link accepts in `seconds` of simulated time (sending heartbeats
    so that the blimp keeps streaming)."""
    n = 0
    for _ in range(round(seconds / 0.05)):
        world.step(0.05)
        n += sum(m.get_type() == "BLIMP_STATE" for m in link.poll(world.time_us * 1e-6))
    return n


def forged_heartbeat(dialect) -> bytes:
    """The attack frame: a HEARTBEAT claiming blimp 1 (component 1) on link id 0 (the radio port
    that names the blimp's own signatures), signed with a wrong key, 10 years ahead."""
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = WRONG_KEY
    mav.signing.link_id = 0
    mav.signing.timestamp = signing_timestamp() + TEN_YEARS_TS
    mav.signing.sign_outgoing = True
    return mav.heartbeat_encode(dialect.MAV_TYPE_AIRSHIP, dialect.MAV_AUTOPILOT_GENERIC, 0, 0,
                                dialect.MAV_STATE_ACTIVE).pack(mav)


@needs_firmware
def test_one_forged_frame_does_not_blind_the_link(dialect):
    with World(1, seed=3, scenario="line", cameras=False, radio="ideal") as world:
        key_over_wire(world, KEY)
        link = Link("world:1", 1, signing_key=KEY, dialect=dialect)
        link.transport, link.opened_at_s, link.stats.connected = PipeTransport(world.link(1)), \
            0.0, True
        link.send_heartbeat()
        before = states(link, world, 1.5)
        assert before >= 20, before                 # TEL_STATE_HZ 20: the link hears the blimp
        streams = dict(link.mav.signing.stream_timestamps)
        # the forged frame arrives on the radio between two genuine ones; a heartbeat passes
        # unsigned by design (the operator sees who is there), but not as a signed one
        got = link.feed(forged_heartbeat(dialect), world.time_us * 1e-6)
        assert [m.get_signed() for m in got] == [False]
        assert link.mav.signing.stream_timestamps == streams   # nothing of it was kept
        after = states(link, world, 1.5)
        assert after >= 20, f"{before} BLIMP_STATE before the forged frame, {after} after"


@pytest.mark.parametrize("case,key,ahead", [
    ("wrong_key_far_future", WRONG_KEY, TEN_YEARS_TS),
    ("wrong_key_now", WRONG_KEY, 0),
    ("good_key_far_future", KEY, TEN_YEARS_TS),   # a real key does move the stream (as it should)
])
def test_only_a_verified_signature_moves_a_stream(dialect, case, key, ahead):
    link = Link("world:1", 1, signing_key=KEY, dialect=dialect)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.link_id = key, 0
    mav.signing.timestamp, mav.signing.sign_outgoing = signing_timestamp() + ahead, True
    frame = mav.blimp_state_encode(1, 0, 0, 0, 0, 0, 0, 1.0, 0, 0, [0, 0, 0, 0], 0, 0, 0, 0, 0,
                                   0, 0, 100).pack(mav)
    got = link.feed(frame, 0.0)
    moved = (0, 1, 1) in link.mav.signing.stream_timestamps
    assert moved == (key == KEY)
    assert [m.get_type() for m in got] == (["BLIMP_STATE"] if key == KEY else [])
