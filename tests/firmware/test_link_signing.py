"""MAVLink 2 signing on the firmware's link (DESIGN.md contract 6; issues 3, 10): a keyed blimp
obeys only frames signed with its key and rising timestamps, stays visible (signed heartbeats out;
unsigned ones in, which do not feed the link-loss timer), takes SETUP_SIGNING on the wired port
(which also sets the signing clock, backwards too), or over the radio signed with the current key,
or unsigned over the radio only while it has no key and SIG_RADIO_SETUP allows it. Key and
timestamp survive reboots; a corrupt key store locks the radio. pymavlink is the ground station
and the attacker."""

from __future__ import annotations

import ctypes

import pytest

from tests.firmware import linkbus as lb

NEW_KEY = bytes(range(201, 233))
ZERO_KEY = bytes(32)


def stamp(blimp, mav) -> None:
    """The ground station's signing clock runs with the simulated time, as a real one would."""
    mav.signing.timestamp = max(mav.signing.timestamp, lb.TS_2026 + blimp.now_us // 10)


def signed(blimp, mav, build):
    stamp(blimp, mav)
    return build(mav)


@pytest.fixture
def blimp(fwlib, dialect):
    """A blimp keyed with KEY over its wired port, as `blimp-gs keys install` does."""
    b = lb.Blimp(lb.bind(fwlib), dialect).boot()
    b.step(0.1)
    plain = lb.gcs(dialect)
    b.send(lb.setup_signing(plain, lb.KEY, lb.TS_2026), port=lb.WIRED)
    assert b.lib.link_signing_active()
    b.rx_key = lb.KEY
    b.step(0.1)
    b.recv(lb.RADIO), b.recv(lb.WIRED)
    return b


@pytest.fixture
def gs(dialect):
    """The operator's ground station: signs with KEY."""
    return lb.gcs(dialect, lb.KEY)


def state(blimp):
    blimp.step(0.2)
    blimp.take(lb.WIRED)
    return lb.of_type(blimp.recv(), "BLIMP_STATE")[-1]


def arm_cmd(dialect, value: float):
    return lambda m: lb.command(dialect, m, dialect.MAV_CMD_COMPONENT_ARM_DISARM, value)


def test_key_set_over_an_unkeyed_link_signs_everything_out(blimp, gs, dialect):
    blimp.step(2.0)
    msgs = blimp.recv()  # parsed with KEY: only frames that verify come through
    beats = lb.of_type(msgs, "HEARTBEAT")
    assert len(beats) == 2 and all(m._signed for m in beats)
    assert all(m._signed for m in msgs)
    # a parser with another key accepts none of them
    blimp.rx_key = lb.OTHER_KEY
    blimp.step(2.0)
    assert blimp.recv() == []


ATTACKS = [
    # (case, key the attacker signs with (None: unsigned), what it sends, counter that grows)
    ("unsigned_setpoint", None, "setpoint", "rx_unsigned"),
    ("wrong_key_setpoint", lb.OTHER_KEY, "setpoint", "rx_bad_signature"),
    ("unsigned_arm", None, "arm", "rx_unsigned"),
    ("wrong_key_arm", lb.OTHER_KEY, "arm", "rx_bad_signature"),
    ("unsigned_param_set", None, "param_set", "rx_unsigned"),
    ("wrong_key_param_set", lb.OTHER_KEY, "param_set", "rx_bad_signature"),
    ("unsigned_reboot", None, "reboot", "rx_unsigned"),
    ("unsigned_param_list", None, "param_list", "rx_unsigned"),
]


def attack_frame(dialect, mav, what: str) -> bytes:
    if what == "setpoint":
        return lb.setpoint(dialect, mav)
    if what == "arm":
        return lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    if what == "reboot":
        return lb.command(dialect, mav, dialect.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
    if what == "param_list":
        return mav.param_request_list_encode(1, 1).pack(mav)
    return lb.param_set(mav, "TEL_STATE_HZ", 2.0, dialect.MAV_PARAM_TYPE_REAL32)


@pytest.mark.parametrize("case,key,what,counter", ATTACKS, ids=[a[0] for a in ATTACKS])
def test_keyed_link_refuses(blimp, gs, dialect, case, key, what, counter):
    # armed by the operator first, so that a refused setpoint is visible in BLIMP_STATE
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)) if what != "arm" else b"", steps=2)
    before = state(blimp)
    tel_state_hz = blimp.lib.param_get(blimp.param_id("TEL_STATE_HZ"))
    stats0 = blimp.stats()
    reboots = blimp.lib.host_reboot_requests()
    attacker = lb.gcs(dialect, key, timestamp=lb.TS_2026 + blimp.now_us // 10 + 1000)
    blimp.send(attack_frame(dialect, attacker, what), steps=2)
    blimp.step(0.3)
    msgs = blimp.recv()
    after = lb.of_type(msgs, "BLIMP_STATE")[-1]
    assert getattr(blimp.stats(), counter) == getattr(stats0, counter) + 1
    assert lb.of_type(msgs, "COMMAND_ACK") == [] and lb.of_type(msgs, "PARAM_VALUE") == []
    assert after.armed == before.armed and after.mode == dialect.BLIMP_SETPOINT_MODE_HOLD
    assert blimp.lib.param_get(blimp.param_id("TEL_STATE_HZ")) == tel_state_hz != 2.0
    assert blimp.lib.host_reboot_requests() == reboots
    if what == "setpoint":
        assert after.setpoints_rejected == before.setpoints_rejected + 1


OBEYED = [
    # (case, what the operator sends signed, what proves it was obeyed)
    ("arm", "arm", "COMMAND_ACK"),
    ("param_set", "param_set", "PARAM_VALUE"),
    ("param_list", "param_list", "PARAM_VALUE"),
]


@pytest.mark.parametrize("case,what,reply", OBEYED, ids=[o[0] for o in OBEYED])
def test_keyed_link_obeys_correctly_signed(blimp, gs, dialect, case, what, reply):
    blimp.send(signed(blimp, gs, lambda m: attack_frame(dialect, m, what)), steps=2)
    msgs = blimp.recv()
    assert lb.of_type(msgs, reply) and all(m._signed for m in lb.of_type(msgs, reply))
    assert blimp.stats().rx_unsigned == blimp.stats().rx_bad_signature == 0


def test_signed_setpoint_is_applied(blimp, gs, dialect):
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    rejected = state(blimp).setpoints_rejected
    blimp.send(signed(blimp, gs, lambda m: lb.setpoint(dialect, m)), steps=2)
    after = state(blimp)
    assert after.mode == dialect.BLIMP_SETPOINT_MODE_OPERATOR
    assert after.setpoints_rejected == rejected


def test_replayed_frame_is_refused(blimp, gs, dialect):
    arm = signed(blimp, gs, arm_cmd(dialect, 1.0))
    blimp.send(arm, steps=2)
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 0.0)), steps=2)
    assert state(blimp).armed == 0
    blimp.recv()
    blimp.send(arm, steps=2)  # an eavesdropper repeats the recorded arm command
    assert state(blimp).armed == 0
    assert blimp.stats().rx_replay == 1


def test_unsigned_heartbeat_passes_but_does_not_keep_the_link(blimp, gs, dialect):
    """The operator sees peers' heartbeats, but only signed traffic feeds the link-loss timer."""
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    timeout = blimp.lib.param_get(blimp.param_id("FS_LINK_TIMEOUT"))
    link_lost = dialect.BLIMP_FAILSAFE_LINK_LOST
    plain = lb.gcs(dialect)
    packets = blimp.stats().rx_packets
    for _ in range(round((timeout + 1.0) / 0.5)):
        blimp.send(lb.heartbeat(dialect, plain), steps=50)
    assert blimp.stats().rx_packets >= packets + round((timeout + 1.0) / 0.5)
    assert blimp.stats().rx_unsigned == 0
    assert state(blimp).failsafe & link_lost
    # the same with signed heartbeats keeps the link
    blimp.boot(erase=False)
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    for _ in range(round((timeout + 1.0) / 0.5)):
        blimp.send(signed(blimp, gs, lambda m: lb.heartbeat(dialect, m)), steps=50)
    assert not state(blimp).failsafe & link_lost


SETUPS = [
    # (case, port, key the SETUP_SIGNING is signed with (None: unsigned), new key, taken?)
    ("radio_unsigned", lb.RADIO, None, NEW_KEY, False),  # anyone on the radio: no
    ("radio_wrong_key", lb.RADIO, lb.OTHER_KEY, NEW_KEY, False),  # signed, but not with our key
    ("radio_current_key", lb.RADIO, lb.KEY, NEW_KEY, True),  # the operator, over the radio
    ("wired_unsigned", lb.WIRED, None, NEW_KEY, True),  # the trusted bench cable
    ("wired_wrong_key", lb.WIRED, lb.OTHER_KEY, NEW_KEY, True),  # the cable is trusted anyway
    ("radio_clear_signed", lb.RADIO, lb.KEY, ZERO_KEY, True),  # all-zero key clears signing
    ("radio_clear_unsigned", lb.RADIO, None, ZERO_KEY, False),  # ... but not for anyone
    ("wired_clear_unsigned", lb.WIRED, None, ZERO_KEY, True),
]


@pytest.mark.parametrize("case,port,signer,new_key,taken", SETUPS, ids=[s[0] for s in SETUPS])
def test_setup_signing_rules(blimp, dialect, case, port, signer, new_key, taken):
    sender = lb.gcs(dialect, signer)
    stamp(blimp, sender)
    blimp.send(
        lb.setup_signing(sender, new_key, lb.TS_2026 + blimp.now_us // 10), port=port, steps=2
    )
    active_key = (new_key if new_key != ZERO_KEY else None) if taken else lb.KEY
    assert blimp.lib.link_signing_active() == (active_key is not None)
    blimp.rx_key = active_key
    msgs = blimp.recv(port)
    if not taken:
        assert blimp.stats().signing_refused == 1
        assert any("SETUP_SIGNING refused" in t for t in lb.texts(msgs))
    else:
        assert blimp.stats().signing_refused == 0
        assert any(t.startswith("signing: key") for t in lb.texts(msgs))
    # the key in force is the one that now commands the blimp
    gs = lb.gcs(dialect, active_key, timestamp=lb.TS_2026 + blimp.now_us // 10 + 10)
    blimp.send(lb.command(dialect, gs, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=2)
    acks = lb.of_type(blimp.recv(), "COMMAND_ACK")
    assert [a.result for a in acks] == [dialect.MAV_RESULT_ACCEPTED]


def swarm_role(mav, members) -> bytes:
    n = len(members)
    pad = [0] * (16 - n)
    return mav.blimp_swarm_role_encode(1000, 1, members[0], n, list(members) + pad,
                                       [1] + [2] * (n - 1) + pad, [0] + [members[0]] * (n - 1)
                                       + pad, 0).pack(mav)


ACTIVITY = [
    # (case, link id it is signed with, what the ground station sends every 0.5 s, keeps link?)
    ("heartbeat_on_our_link", 1, "heartbeat", True),
    ("heartbeat_of_blimp_2s_link", 2, "heartbeat", False),     # relayed from another link
    ("role_on_our_link", 1, "role_1_2", True),
    ("role_of_blimp_2s_link", 2, "role_1_2", False),           # lists us, but blimp 2's link
    ("role_without_us", 1, "role_2_3", False),                 # not about us
    ("broadcast_command", 1, "request_broadcast", False),      # obeyed, but not our target
    ("command_to_us", 1, "request_ours", True),
]


@pytest.mark.parametrize("case,link_id,what,keeps", ACTIVITY, ids=[a[0] for a in ACTIVITY])
def test_link_activity_is_traffic_for_this_blimp(blimp, gs, dialect, case, link_id, what, keeps):
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    timeout = blimp.lib.param_get(blimp.param_id("FS_LINK_TIMEOUT"))
    other = lb.gcs(dialect, lb.KEY, link_id=link_id)
    frames = {
        "heartbeat": lambda m: lb.heartbeat(dialect, m),
        "role_1_2": lambda m: swarm_role(m, [1, 2]),
        "role_2_3": lambda m: swarm_role(m, [2, 3]),
        "request_broadcast": lambda m: lb.command(dialect, m, dialect.MAV_CMD_REQUEST_MESSAGE,
                                                  float(dialect.MAVLINK_MSG_ID_HEARTBEAT),
                                                  target=0),
        "request_ours": lambda m: lb.command(dialect, m, dialect.MAV_CMD_REQUEST_MESSAGE,
                                             float(dialect.MAVLINK_MSG_ID_HEARTBEAT)),
    }
    packets = blimp.stats().rx_packets
    for _ in range(round((timeout + 1.0) / 0.5)):
        blimp.send(signed(blimp, other, frames[what]), steps=50)
    assert blimp.stats().rx_packets >= packets + round((timeout + 1.0) / 0.5)
    assert blimp.stats().rx_bad_signature == blimp.stats().rx_replay == 0   # all genuine
    lost = bool(state(blimp).failsafe & dialect.BLIMP_FAILSAFE_LINK_LOST)
    assert lost == (not keeps)


UNKEYED_SETUPS = [
    # (case, SIG_RADIO_SETUP, port, taken?)
    ("radio_by_default", 0, lb.RADIO, False),   # whoever is in radio range: not by default
    ("radio_when_allowed", 1, lb.RADIO, True),  # a bench blimp, on purpose
    ("wired_by_default", 0, lb.WIRED, True),    # the trusted port, always
]


@pytest.mark.parametrize("case,allow,port,taken", UNKEYED_SETUPS,
                         ids=[u[0] for u in UNKEYED_SETUPS])
def test_unkeyed_blimp_takes_a_key_over_the_radio_only_when_allowed(fwlib, dialect, case, allow,
                                                                    port, taken):
    b = lb.Blimp(lb.bind(fwlib), dialect).boot()
    assert b.lib.param_get(b.param_id("SIG_RADIO_SETUP")) == 0.0   # the default
    assert b.lib.param_set(b.param_id("SIG_RADIO_SETUP"), float(allow))
    b.step(0.1)
    b.recv(lb.RADIO), b.recv(lb.WIRED)
    b.send(lb.setup_signing(lb.gcs(dialect), lb.KEY, lb.TS_2026), port=port, steps=2)
    assert b.lib.link_signing_active() == taken
    assert b.stats().signing_refused == (0 if taken else 1)
    msgs = b.recv(port)
    if not taken:
        assert "SETUP_SIGNING refused: key it over the wire" in lb.texts(msgs)
        # and the attacker's key commands nothing: the blimp is still open, unsigned
        b.send(lb.command(dialect, lb.gcs(dialect, lb.KEY, timestamp=lb.TS_2026 + 10**5),
                          dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=2)
        assert not any(m._signed for m in b.recv())
    else:
        assert "signing: key set, signed traffic only" in lb.texts(msgs)


@pytest.mark.parametrize("port,taken", [(lb.RADIO, False), (lb.WIRED, True)],
                         ids=["radio", "wired"])
def test_radio_keying_switch_is_set_over_the_wire_only(fwlib, dialect, port, taken):
    """Unkeyed, the radio may set parameters, but not SIG_RADIO_SETUP: else whoever is in range
    would switch radio keying on and key the blimp with the next frame."""
    b = lb.Blimp(lb.bind(fwlib), dialect).boot()
    b.step(0.1)
    b.recv(lb.RADIO), b.recv(lb.WIRED)
    plain = lb.gcs(dialect)
    b.send(lb.param_set(plain, "SIG_RADIO_SETUP", 1.0, dialect.MAV_PARAM_TYPE_UINT8), port=port,
           steps=2)
    assert b.lib.param_get(b.param_id("SIG_RADIO_SETUP")) == (1.0 if taken else 0.0)
    if not taken:
        assert "SIG_RADIO_SETUP refused: set it over the wire" in lb.texts(b.recv(port))
    b.send(lb.setup_signing(plain, lb.KEY, lb.TS_2026), port=lb.RADIO, steps=2)
    assert b.lib.link_signing_active() == taken


CLOCK_SETS = [
    # (case, port of the second SETUP_SIGNING, signed with the current key, clock goes back?)
    ("wired_sets_it_back", lb.WIRED, False, True),      # the trusted port undoes a far-future clock
    ("radio_never_back", lb.RADIO, True, False),        # the operator over the radio: never back
]


@pytest.mark.parametrize("case,port,sign,back", CLOCK_SETS, ids=[c[0] for c in CLOCK_SETS])
def test_wired_setup_signing_sets_the_clock_even_backwards(blimp, dialect, case, port, sign, back):
    ten_years = 10 * 365 * 24 * 3600 * 100_000
    future = lb.TS_2026 + ten_years
    # first the clock is put 10 years ahead (an attacker's initial_timestamp, or a bad RTC)
    blimp.send(lb.setup_signing(lb.gcs(dialect), lb.KEY, future), port=lb.WIRED, steps=2)
    blimp.step(0.2)
    assert min(frame_timestamps(blimp, blimp.take())) >= future
    # the owner sets a key again, at today's time
    now_ts = lb.TS_2026 + blimp.now_us // 10
    sender = lb.gcs(dialect, lb.KEY, timestamp=future + 10**6) if sign else lb.gcs(dialect)
    blimp.send(lb.setup_signing(sender, NEW_KEY, now_ts), port=port, steps=2)
    blimp.rx_key = NEW_KEY
    blimp.parsers = {}      # a fresh receiver: pymavlink's remembers the far-future stream
    blimp.take(lb.WIRED)
    blimp.step(0.3)
    stamps = frame_timestamps(blimp, blimp.take())
    assert stamps
    if back:
        assert now_ts <= min(stamps) and max(stamps) < now_ts + 10**6   # within 10 s of today
    else:
        assert min(stamps) > future
    # a ground station signing with today's clock is obeyed only when the clock went back
    gs = lb.gcs(dialect, NEW_KEY, timestamp=lb.TS_2026 + blimp.now_us // 10 + 10)
    blimp.send(lb.command(dialect, gs, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=2)
    acks = lb.of_type(blimp.recv(), "COMMAND_ACK")
    assert [a.result for a in acks] == ([dialect.MAV_RESULT_ACCEPTED] if back else [])
    # and the new clock is what the key store keeps: after a power cut it is still today
    blimp.boot(erase=False)
    blimp.step(0.1)
    after = frame_timestamps(blimp, blimp.take())
    assert after and (max(after) < now_ts + 10**7 if back else min(after) > future)


def test_setup_signing_for_another_blimp_is_ignored(blimp, dialect):
    plain = lb.gcs(dialect)
    setups = blimp.stats().signing_setups
    blimp.send(lb.setup_signing(plain, NEW_KEY, target=7), port=lb.WIRED, steps=2)
    assert blimp.stats().signing_setups == setups and blimp.stats().signing_refused == 0
    assert blimp.lib.link_signing_active()


def frame_timestamps(blimp, data: bytes) -> list[int]:
    return [lb.signature_timestamp(bytes(m.get_msgbuf())) for m in blimp.parse(data) if m._signed]


REBOOTS = [
    # (case, commanded through MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, or a power cut)
    ("commanded", True),
    ("power_cut", False),
]


@pytest.mark.parametrize("case,commanded", REBOOTS, ids=[r[0] for r in REBOOTS])
def test_key_and_timestamp_survive_a_reboot(blimp, gs, dialect, case, commanded):
    recorded = []
    for _ in range(8):  # 8 s of signed traffic
        frame = signed(blimp, gs, arm_cmd(dialect, 0.0))
        recorded.append(frame)
        blimp.send(frame, steps=100)
    if commanded:
        blimp.send(
            signed(
                blimp,
                gs,
                lambda m: lb.command(dialect, m, dialect.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0),
            ),
            steps=20,
        )
    before = frame_timestamps(blimp, blimp.take())
    assert len(before) > 10
    blimp.take(lb.WIRED)
    blimp.boot(erase=False)
    assert blimp.lib.link_signing_active()
    blimp.step(0.1)
    after = frame_timestamps(blimp, blimp.take())
    assert after and min(after) > max(before)  # never backwards across the reboot
    # every frame recorded before the reboot is refused as a replay, the last one too: after a
    # power cut the stored timestamp may lag it by up to half a margin ...
    for frame in (recorded[0], recorded[-1]):
        replays = blimp.stats().rx_replay
        blimp.send(frame, steps=2)
        assert blimp.stats().rx_replay == replays + 1
        assert lb.of_type(blimp.recv(), "COMMAND_ACK") == []
    # ... while fresh signed traffic is obeyed (the ground station signs above the newest
    # timestamp it has seen, the blimp's among them, as pymavlink does), and unsigned is not
    gs.signing.timestamp = max(gs.signing.timestamp, max(after))
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    assert [a.result for a in lb.of_type(blimp.recv(), "COMMAND_ACK")] == [
        dialect.MAV_RESULT_ACCEPTED
    ]
    blimp.send(
        lb.command(dialect, lb.gcs(dialect), dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), steps=2
    )
    assert lb.of_type(blimp.recv(), "COMMAND_ACK") == []


def test_corrupt_key_store_locks_the_radio(blimp, gs, dialect):
    raw = bytes(64)
    n = blimp.lib.host_storage_raw(lb.SLOT_SIGNING, raw, len(raw))
    assert n > 40
    blimp.lib.host_storage_corrupt(lb.SLOT_SIGNING, 10, 0x04)  # one bit of the key
    blimp.boot(erase=False)
    blimp.step(0.1)
    blimp.rx_key = None  # holding no key it trusts, the blimp sends unsigned
    msgs = blimp.recv()
    assert any("key store corrupt" in t for t in lb.texts(msgs))
    assert lb.of_type(msgs, "HEARTBEAT") and not any(m._signed for m in msgs)
    assert blimp.lib.link_signing_active()
    # nothing over the radio is obeyed, signed with the old key or not
    for sender in (gs, lb.gcs(dialect)):
        blimp.send(signed(blimp, sender, arm_cmd(dialect, 1.0)), steps=2)
        assert lb.of_type(blimp.recv(), "COMMAND_ACK") == []
    # the operator re-keys over the wire, and the radio works again
    blimp.send(
        lb.setup_signing(lb.gcs(dialect), lb.KEY, lb.TS_2026 + blimp.now_us // 10), port=lb.WIRED
    )
    blimp.rx_key = lb.KEY
    blimp.recv()
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    assert [a.result for a in lb.of_type(blimp.recv(), "COMMAND_ACK")] == [
        dialect.MAV_RESULT_ACCEPTED
    ]


def test_setup_signing_with_a_wrapping_timestamp_is_refused(blimp, dialect):
    """A 48-bit signature timestamp near its end would wrap and make every later frame a replay."""
    blimp.send(lb.setup_signing(lb.gcs(dialect), NEW_KEY, 2**48 - 1), port=lb.WIRED, steps=2)
    assert blimp.stats().signing_refused == 1
    assert any("timestamp out of range" in t for t in lb.texts(blimp.recv(lb.WIRED)))
    gs = lb.gcs(dialect, lb.KEY, timestamp=lb.TS_2026 + blimp.now_us // 10 + 10)
    blimp.send(lb.command(dialect, gs, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=2)
    assert [a.result for a in lb.of_type(blimp.recv(), "COMMAND_ACK")] == [
        dialect.MAV_RESULT_ACCEPTED
    ]


def test_refusals_show_in_sys_status(blimp, dialect):
    attacker = lb.gcs(dialect, lb.OTHER_KEY, timestamp=lb.TS_2026 + 10**6)
    plain = lb.gcs(dialect)
    frames = [lb.setpoint(dialect, attacker) for _ in range(3)] + [
        lb.setpoint(dialect, plain) for _ in range(2)
    ]
    blimp.send(frames, steps=2)
    blimp.step(1.0)
    status = lb.of_type(blimp.recv(), "SYS_STATUS")[-1]
    assert status.errors_count2 == 5  # signature refusals: 3 wrong key + 2 unsigned
    assert status.errors_comm >= 5
    assert status.errors_count3 == 5  # setpoints refused


def test_unsigned_setpoint_for_another_blimp_is_not_counted_as_ours(blimp, gs, dialect):
    blimp.send(signed(blimp, gs, arm_cmd(dialect, 1.0)), steps=2)
    before = state(blimp).setpoints_rejected
    blimp.send(lb.setpoint(dialect, lb.gcs(dialect), target=7), steps=2)
    assert blimp.stats().rx_unsigned == 1
    assert state(blimp).setpoints_rejected == before


def test_ground_station_heard_after_many_signed_peers(blimp, dialect):
    """A swarm on one radio: 20 peer blimps' signed heartbeats take signing-stream slots, and a
    ground station that starts talking afterwards is still obeyed."""
    ts = lb.TS_2026 + blimp.now_us // 10
    peers = [lb.gcs(dialect, lb.KEY, timestamp=ts, sysid=10 + k) for k in range(20)]
    blimp.send([lb.heartbeat(dialect, p) for p in peers], steps=2)
    assert blimp.stats().rx_packets >= 20 and blimp.stats().rx_bad_signature == 0
    gs = lb.gcs(dialect, lb.KEY, timestamp=ts + 100)
    blimp.send(lb.command(dialect, gs, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), steps=2)
    acks = lb.of_type(blimp.recv(), "COMMAND_ACK")
    assert [a.result for a in acks] == [dialect.MAV_RESULT_ACCEPTED]


HIL_INPUTS = [
    # (case, key the HIL_SENSOR is signed with (None: unsigned), HIL switched on?)
    ("unsigned", None, False),        # nobody on the radio replaces the blimp's sensors
    ("wrong_key", lb.OTHER_KEY, False),
    ("signed", lb.KEY, True),         # the simulator, holding the swarm key
]


@pytest.mark.parametrize("case,key,taken", HIL_INPUTS, ids=[h[0] for h in HIL_INPUTS])
def test_hil_sensor_needs_a_signature_on_a_keyed_link(blimp, dialect, case, key, taken):
    blimp.lib.hil_reset()
    blimp.lib.hil_active.restype = ctypes.c_bool
    sim = lb.gcs(dialect, key, timestamp=lb.TS_2026 + blimp.now_us // 10 + 100)
    frame = sim.hil_sensor_encode(blimp.now_us, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0, 0, 0, 101325.0,
                                  0.0, 0.0, 20.0, 0x3F).pack(sim)
    blimp.send(frame, steps=2)
    assert blimp.lib.hil_active() is taken
    blimp.lib.hil_reset()



def test_frames_cut_anywhere_are_parsed_alike(blimp, gs, dialect):
    # The link takes a frame's payload and its signature in runs (link.c take_run), across reads
    # and iterations; the same stream, whole or cut into chunks of any size, gives the same counts:
    # every intact signed setpoint obeyed, a flipped payload byte a bad CRC, a flipped signature
    # byte (the last one, checked by the library's own step, included) a bad signature.
    counts = []
    for chunk in (None, 1, 2, 3, 7, 13, 64):
        frames = []
        for k in range(12):
            f = bytearray(signed(blimp, gs, lambda m, k=k: lb.setpoint(dialect, m, seq=k)))
            if k % 3 == 1:
                f[10 + k // 3] ^= 0x10  # payload (after the 10-byte header)
            elif k % 3 == 2:
                f[-1 - k // 3] ^= 0x01  # the 6 signature bytes end the frame
            frames.append(bytes(f))
        stream = b"".join(frames)
        before = blimp.stats()
        if chunk is None:
            blimp.send(stream, steps=2)
        else:
            for i in range(0, len(stream), chunk):
                blimp.inject(stream[i : i + chunk])
                blimp.step(steps=1)
            blimp.step(steps=1)
        after = blimp.stats()
        counts.append({n: getattr(after, n) - getattr(before, n) for n in STREAM_COUNTS})
    assert counts[0]["setpoints"] == counts[0]["rx_packets"] == counts[0]["rx_bad_signature"] == 4
    # (the library reports a signed frame's bad CRC twice: at its CRC bytes and after its signature)
    assert counts[0]["rx_bad_crc"] == 8
    assert all(c == counts[0] for c in counts), counts


STREAM_COUNTS = (
    "rx_packets",
    "rx_bad_crc",
    "rx_bad_signature",
    "rx_unsigned",
    "rx_replay",
    "setpoints",
)
