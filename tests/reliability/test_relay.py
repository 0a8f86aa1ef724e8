"""A relay on a keyed swarm (issue 19, hole 3): the ground station has lost blimp 1's radio and
talks only to blimp 2, and someone repeats every frame of blimp 2's link into blimp 1's radio.
Those frames are genuine (the swarm key, rising timestamps), but they are blimp 2's traffic: they
must not keep blimp 1's link-lost failsafe off. The real ground-station `Link`s over a World's
pipes, the SITL firmware keyed over its wired ports, lockstep time.
"""

from __future__ import annotations

import pytest

import mavlink_dialect
from groundstation.keys import signing_timestamp
from groundstation.link import Link
from groundstation.swarm import Swarm
from sitl.lockstep import PipeTransport
from sitl.world import World

from .conftest import needs_firmware

D = mavlink_dialect.load()
KEY = bytes(range(7, 39))
LINK_TIMEOUT_S = 5.0          # firmware/params.toml FS_LINK_TIMEOUT


class Relay(PipeTransport):
    """Blimp 2's radio pipe, and a repeater that writes every uplink byte into blimp 1's too."""

    def __init__(self, pipe, into):
        super().__init__(pipe)
        self.into = into
        self.relayed = 0

    def write(self, buf: bytes) -> int:
        self.into.write(bytes(buf))
        self.relayed += 1
        return super().write(buf)


def keyed_link(world, k: int, transport) -> Link:
    link = Link(f"world:{k}", k, signing_key=KEY, dialect=D)
    link.transport, link.opened_at_s, link.stats.connected = transport, 0.0, True
    return link


@needs_firmware
@pytest.mark.parametrize("relay", [False, True], ids=["no_relay", "relay"])
def test_relayed_frames_of_another_blimp_do_not_keep_the_link(relay):
    with World(2, seed=5, scenario="line", cameras=False, radio="ideal") as world:
        for k in world.sysids:          # keyed over the wire, as `blimp-gs keys install` does
            mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
            world.wired(k).write(D.MAVLink_setup_signing_message(
                k, 1, list(KEY), signing_timestamp()).pack(mav))
        world.step(0.2)
        one = keyed_link(world, 1, PipeTransport(world.link(1)))
        two_pipe = Relay(world.link(2), world.link(1)) if relay else PipeTransport(world.link(2))
        two = keyed_link(world, 2, two_pipe)
        one.send(D.MAVLink_command_long_message(1, 1, D.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                                0, 0, 0, 0, 0))
        swarm = Swarm((1, 2), 1)
        armed_at = lost_at = None
        next_tx, t = 0.0, 0.0
        while t < LINK_TIMEOUT_S + 3.0:
            world.step(0.05)
            t = world.time_us * 1e-6
            if t >= next_tx:            # from now on only blimp 2 is spoken to: 2 Hz, as fly does
                two.send_heartbeat()
                two.send(D.MAVLink_blimp_swarm_role_message(**swarm.role_message(int(t * 1e3))))
                next_tx += 0.5
            two.poll(t)
            for m in one.poll(t):
                if m.get_type() != "BLIMP_STATE" or not m.get_signed():
                    continue
                if m.armed and armed_at is None:
                    armed_at = t
                if m.failsafe & D.BLIMP_FAILSAFE_LINK_LOST and lost_at is None:
                    lost_at = t
        assert armed_at is not None and armed_at < 0.5         # the arm command was obeyed
        if relay:
            assert two_pipe.relayed >= 2 * (LINK_TIMEOUT_S + 2)   # the relay was busy
        # the last frame for blimp 1 was the arm command at 0.2 s: link lost FS_LINK_TIMEOUT later
        assert lost_at is not None, "blimp 1 never declared its link lost"
        assert lost_at == pytest.approx(0.2 + LINK_TIMEOUT_S, abs=0.3), lost_at
