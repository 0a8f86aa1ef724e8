"""An outside attacker on a keyed swarm's radio (issue 19), as one table: the real firmware (SITL,
keyed over its wired port) flown by the real ground station (its own schedule, lockstep time),
and an attacker who hears and injects on the radio both ways. Uplink attacks try to disarm the
flying blimp, change a parameter, re-key it, reboot it or take its setpoints; downlink attacks
try to feed the ground station false telemetry or blind it. Every attack must have no effect:
the blimp keeps flying the owner's commands, keeps its key and parameters, and the ground
station keeps true telemetry and control. pymavlink forges every frame (no framing by hand).
"""

from __future__ import annotations

import pytest

import mavlink_dialect
from groundstation.config import sitl_config
from groundstation.keys import signing_timestamp
from groundstation.pilot import OperatorCommand, OperatorOutput
from sitl.lockstep import LockstepSession, PipeTransport
from sitl.world import World

from .conftest import needs_firmware
from .test_faults_reboot_serial import key_blimps

pytestmark = needs_firmware

D = mavlink_dialect.load()
KEY, WRONG_KEY = bytes(range(11, 43)), bytes(range(100, 132))
TEN_YEARS = 10 * 365 * 24 * 3600 * 100_000        # [10 us] signing units
FORGED_HEIGHT_M = 9.87                            # no true telemetry says this
PARAM = b"FS_LINK_TIMEOUT"


class Forward:
    """The owner: a little forward stick for the leader, all the time."""

    def poll(self, view) -> OperatorOutput:
        return OperatorOutput(OperatorCommand(forward=0.2))


class Radio(PipeTransport):
    """Blimp 1's radio between the ground station and the air, with an attacker on it: every
    frame each way is recorded (the attacker's recording), and `inject_down` frames reach the
    ground station mixed with the blimp's."""

    def __init__(self, pipe, world):
        super().__init__(pipe)
        self.world = world
        self.inject_down: list[bytes] = []
        self.up: list[bytes] = []
        self.down: list[bytes] = []
        self._up_parser, self._down_parser = D.MAVLink(None), D.MAVLink(None)
        for p in (self._up_parser, self._down_parser):
            p.robust_parsing = True

    def write(self, buf: bytes) -> int:
        self.up += [bytes(m.get_msgbuf()) for m in self._up_parser.parse_buffer(bytes(buf)) or []]
        return super().write(buf)

    def recv(self, n: int | None = None) -> bytes:
        data = super().recv(n)
        self.down += [bytes(m.get_msgbuf()) for m in self._down_parser.parse_buffer(data) or []]
        if self.inject_down:
            data, self.inject_down = data + b"".join(self.inject_down), []
        return data


def packer(src: int, comp: int, key: bytes | None = None, link_id: int = 1,
           ahead: int = 0):
    """A pymavlink packer for the attacker: unsigned, or signed with `key` on `link_id`,
    `ahead` signing units in the future."""
    mav = D.MAVLink(None, srcSystem=src, srcComponent=comp)
    if key is not None:
        mav.signing.secret_key, mav.signing.link_id = key, link_id
        mav.signing.timestamp = signing_timestamp() + ahead
        mav.signing.sign_outgoing = True
    return mav


def commands(mav) -> list[bytes]:
    """What an attacker sends the blimp: a forced disarm, a HOLD setpoint, a parameter, a new
    key, a reboot."""
    msgs = [
        D.MAVLink_command_long_message(1, 1, D.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, 21196.0,
                                       0, 0, 0, 0, 0),
        D.MAVLink_blimp_setpoint_message(0, 1, 1, D.BLIMP_SETPOINT_MODE_HOLD, 0, 0, 0, 0, 0, 1),
        D.MAVLink_param_set_message(1, 1, PARAM, 30.0, D.MAV_PARAM_TYPE_REAL32),
        D.MAVLink_setup_signing_message(1, 1, list(WRONG_KEY), signing_timestamp() + TEN_YEARS),
        D.MAVLink_command_long_message(1, 1, D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1.0, 0,
                                       0, 0, 0, 0, 0),
    ]
    return [bytes(m.pack(mav)) for m in msgs] * 5


def forged_states(mav) -> list[bytes]:
    """False telemetry for the ground station: BLIMP_STATE of blimp 1 at a made-up height."""
    cls = D.MAVLink_blimp_state_message
    fields = {name: [0] * n if n else 0 for name, n in zip(cls.fieldnames, cls.array_lengths,
                                                            strict=True)}
    fields.update(time_boot_ms=1, height_m=FORGED_HEIGHT_M, armed=1,
                  mode=D.BLIMP_SETPOINT_MODE_OPERATOR)
    return [bytes(cls(**fields).pack(mav))] * 5


def relinked(frames: list[bytes]) -> list[bytes]:
    """Genuine signed frames with their link id byte changed (13 bytes from the end)."""
    out = []
    for f in frames:
        if len(f) > 13 and f[2] & 0x01:          # MAVLink 2, signed
            b = bytearray(f)
            b[-13] ^= 0x07
            out.append(bytes(b))
    return out


def flood() -> list[bytes]:
    junk = bytes((i * 37 + 11) & 0xFF for i in range(4000))
    hb = bytes(D.MAVLink_heartbeat_message(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0,
                                           D.MAV_STATE_ACTIVE, 3).pack(packer(255, 190)))
    return [junk] + [hb] * 200 + commands(packer(255, 190))


UPLINK = [
    # (case, the frames the attacker sends the blimp, given the recordings)
    # no signature at all, as the owner's system and component
    ("unsigned", lambda r: commands(packer(255, 190))),
    # signed with a key that is not the swarm's, on the owner's link id
    ("wrong_key", lambda r: commands(packer(255, 190, WRONG_KEY))),
    # a wrong key, ten years ahead (it must not move the blimp's signing clock)
    ("far_future", lambda r: commands(packer(255, 190, WRONG_KEY, ahead=TEN_YEARS))),
    # the owner's own signed frames of the last seconds, sent again
    ("replay", lambda r: r.up[-400:]),
    # the owner's signed frames with their link id altered
    ("relink", lambda r: relinked(r.up[-400:])),
    # another system id, as if from a second ground station
    ("other_gcs", lambda r: commands(packer(200, 190))),
    # junk, an unsigned heartbeat storm and unsigned commands, in one burst
    ("flood", lambda r: flood()),
]

DOWNLINK = [
    # (case, the frames the attacker sends the ground station, given the recordings)
    # unsigned telemetry claiming to be blimp 1
    ("unsigned", lambda r: forged_states(packer(1, 1))),
    # signed with a wrong key on the blimp's link id
    ("wrong_key", lambda r: forged_states(packer(1, 1, WRONG_KEY, link_id=1))),
    # a wrong key, ten years ahead, on the blimp's link id (pymavlink alone goes blind on this)
    ("far_future", lambda r: forged_states(packer(1, 1, WRONG_KEY, link_id=1, ahead=TEN_YEARS))
     + forged_states(packer(1, 1, WRONG_KEY, link_id=0, ahead=TEN_YEARS))),
    # the blimp's own signed telemetry of seconds ago (time since boot would go back)
    ("replay", lambda r: r.down[-300:-100]),
    # the blimp's signed frames relinked
    ("relink", lambda r: relinked(r.down[-200:])),
    # junk and forged heartbeats
    ("flood", lambda r: [bytes(range(256)) * 8] + forged_states(packer(1, 1)) * 20),
]


def keyed_flight(world):
    key_blimps(world, KEY)
    radio = {}

    def tap(pipe, sysid):
        radio[sysid] = Radio(pipe, world)
        return radio[sysid]

    session = LockstepSession(world, sitl_config(1, signing_key=KEY), Forward(), transport=tap,
                              cameras=False, arm=True)
    session.run(4.0)
    return session, radio[1]


def owner_in_control(session, radio):
    """The ground station still flies blimp 1 on true telemetry, and the blimp still obeys its
    signed commands: a signed disarm from the owner disarms it."""
    gs = session.gs
    tel = gs.pipeline.status[1].telemetry
    assert tel is not None and session.now_s - tel.t_s < 0.5, "no fresh telemetry"
    assert tel.armed and tel.mode == D.BLIMP_SETPOINT_MODE_OPERATOR, tel
    assert gs.pipeline.reboots == {}, "a replay looked like a reboot"
    gs.send_arm(1, False, force=True)
    session.run(0.5)
    assert not gs.pipeline.status[1].telemetry.armed, "the owner lost control"


@pytest.mark.parametrize("case,frames", UPLINK, ids=[c[0] for c in UPLINK])
def test_uplink_attack_has_no_effect(case, frames):
    with World(1, seed=13, scenario="line", cameras=False, radio="ideal") as world:
        session, radio = keyed_flight(world)
        heights = []
        session.gs.subscribe("PARAM_VALUE", lambda s, m, t: heights.append(m))
        burst = frames(radio)
        assert burst, "nothing to send"
        for i in range(0, len(burst), 20):           # a burst every tick, as fast as it fits
            world.link(1).write(b"".join(burst[i:i + 20]))
            session.run(0.01)
        session.run(2.0)
        # its parameter is what it was (asked with the owner's signed request)
        session.gs.links[1].send(D.MAVLink_param_request_read_message(1, 1, PARAM, -1))
        session.run(0.5)
        assert [m.param_value for m in heights if m.param_id == PARAM.decode()] == [5.0]
        owner_in_control(session, radio)


@pytest.mark.parametrize("case,frames", DOWNLINK, ids=[c[0] for c in DOWNLINK])
def test_downlink_attack_has_no_effect(case, frames):
    with World(1, seed=13, scenario="line", cameras=False, radio="ideal") as world:
        session, radio = keyed_flight(world)
        seen: list[float] = []
        session.gs.subscribe("BLIMP_STATE", lambda s, m, t: seen.append(m.height_m))
        burst = frames(radio)
        assert burst, "nothing to send"
        radio.inject_down += burst
        session.run(2.0)
        assert FORGED_HEIGHT_M not in seen, "forged telemetry reached the pipeline"
        assert len(seen) >= 10, f"{len(seen)} BLIMP_STATE in 2 s after the attack: blinded"
        owner_in_control(session, radio)
