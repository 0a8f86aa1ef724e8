"""The MAVLink link (issue 5, "Links") over real UDP sockets on localhost, with pymavlink and
our dialect on both ends: heartbeat out, telemetry in, loss counted from sequence gaps, latency
from TIMESYNC, garbage survived, signing, and reopening after loss."""

from __future__ import annotations

import socket
import time

import pytest

from groundstation.link import Link

KEY = bytes(range(32))


class FakeBlimp:
    """A UDP endpoint that listens and answers whoever wrote last (a simple blimp)."""

    def __init__(self, dialect, sysid=2, key=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.d = dialect
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.rx = dialect.MAVLink(None)
        if key is not None:
            self.rx.signing.secret_key = key
        self.peer = None

    def receive(self):
        data, self.peer = self.sock.recvfrom(65536)
        try:
            return self.rx.parse_buffer(data) or []
        except self.d.MAVError:  # pymavlink refuses a bad signature
            return []

    def pack(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def send(self, msg_or_bytes):
        data = msg_or_bytes if isinstance(msg_or_bytes, bytes) else self.pack(msg_or_bytes)
        self.sock.sendto(data, self.peer)

    def state(self, height=1.2):
        return self.d.MAVLink_blimp_state_message(
            100, 0.0, 0.01, 0.2, 0.0, 0.0, 0.05, height, 0.0, 0.0, [0.1, 0.1, 0.2, 0.2], 0,
            900, 0, 0, 2, 1, 3, 100)

    def close(self):
        self.sock.close()


@pytest.fixture
def blimp(dialect):
    b = FakeBlimp(dialect)
    yield b
    b.close()


def poll_until(link, now, count=1, timeout=2.0):
    got, end = [], time.monotonic() + timeout
    while len(got) < count and time.monotonic() < end:
        got += link.poll(now)
        time.sleep(0.002)
    return got


def test_heartbeat_out_telemetry_in(dialect, blimp):
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(0.0)
    link.send_heartbeat()
    (hb,) = blimp.receive()
    assert hb.get_type() == "HEARTBEAT" and hb.type == dialect.MAV_TYPE_GCS
    assert hb.get_srcSystem() == 255
    blimp.send(blimp.state(height=1.37))
    (msg,) = poll_until(link, 0.5)
    assert msg.get_type() == "BLIMP_STATE" and msg.height_m == pytest.approx(1.37)
    assert link.alive(0.5) and link.stats.rx_messages == 1
    link.close()


def test_loss_is_counted_from_sequence_gaps(dialect, blimp):
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(0.0)
    link.send_heartbeat()
    blimp.receive()
    packets = [blimp.pack(blimp.state()) for _ in range(10)]
    for k, p in enumerate(packets):
        if k not in (3, 4, 7):  # three lost on the air
            blimp.send(p)
    got = poll_until(link, 1.0, count=7)
    assert len(got) == 7
    assert link.stats.rx_lost == 3
    assert 0.0 < link.stats.quality < 1.0
    link.close()


GARBAGE = [
    # (what, bytes)
    ("random", bytes(range(256)) * 3),
    ("truncated", b"\xfd\x1c\x00\x00\x05\x02\x01\x29\xa6\x00"),
    ("bad_crc", None),  # a valid packet with its CRC broken (built in the test)
    ("zeros", bytes(500)),
]


@pytest.mark.parametrize("what,junk", GARBAGE, ids=[c[0] for c in GARBAGE])
def test_garbage_never_raises_and_good_packets_still_pass(dialect, blimp, what, junk):
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(0.0)
    link.send_heartbeat()
    blimp.receive()
    if junk is None:
        good = bytearray(blimp.pack(blimp.state()))
        good[-1] ^= 0xFF
        junk = bytes(good)
    blimp.send(junk)
    blimp.send(blimp.state(height=0.9))
    got = poll_until(link, 1.0)
    assert [m.get_type() for m in got] == ["BLIMP_STATE"]
    assert got[0].height_m == pytest.approx(0.9)
    link.close()


def test_signed_link_signs_what_it_sends(dialect):
    keyed = FakeBlimp(dialect, key=KEY)
    wrong = FakeBlimp(dialect, key=bytes(32))
    try:
        for blimp, accepted in ((keyed, True), (wrong, False)):
            link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, signing_key=KEY, dialect=dialect)
            link.open(0.0)
            link.send(dialect.MAVLink_blimp_setpoint_message(1, 2, 1, 0, 0, 0, 0, 0, 1.0, 1))
            msgs = blimp.receive()
            kinds = [m.get_type() for m in msgs]
            if accepted:
                assert kinds == ["BLIMP_SETPOINT"]
            else:
                assert "BLIMP_SETPOINT" not in kinds
            link.close()
    finally:
        keyed.close()
        wrong.close()


def test_latency_from_timesync_round_trip(dialect, blimp):
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(10.0)
    link.send_timesync(10.0)
    (req,) = blimp.receive()
    assert req.get_type() == "TIMESYNC" and req.tc1 == 0
    blimp.send(dialect.MAVLink_timesync_message(123456789, req.ts1))  # the blimp answers
    poll_until(link, 10.08)  # answered 80 ms later (time passed in)
    assert link.stats.latency_s == pytest.approx(0.04)
    link.close()


def test_latency_from_a_command_ack(dialect, blimp):
    # what our firmware answers: any COMMAND_LONG gets a COMMAND_ACK
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(0.0)
    link.send_ping(20.0)
    assert link.send_ping(20.5) is None          # one probe outstanding at a time
    (req,) = blimp.receive()
    assert req.get_type() == "COMMAND_LONG" and req.target_system == 2
    blimp.send(dialect.MAVLink_command_ack_message(req.command, 3))
    poll_until(link, 20.06)
    assert link.stats.latency_s == pytest.approx(0.03)
    link.close()


def test_a_lost_ping_is_not_answered_by_another_requests_ack(dialect, blimp):
    # the ground station also asks for AUTOPILOT_VERSION with MAV_CMD_REQUEST_MESSAGE, once a
    # second until the blimp answers; a COMMAND_ACK says neither which request it answers. A
    # ping lost at 0 s and the version request sent at 1 s and answered 20 ms later measured
    # a latency of 0.51 s (a lossy radio without any delay then steered 0.5 s ahead)
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, dialect=dialect)
    link.open(0.0)
    link.send_ping(0.0)
    (lost,) = blimp.receive()                    # the blimp never answers this one
    version = dialect.MAVLink_command_long_message(
        2, 1, dialect.MAV_CMD_REQUEST_MESSAGE, 0,
        float(dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0)
    link.send(version)
    (req,) = blimp.receive()
    assert req.param1 == dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    blimp.send(dialect.MAVLink_command_ack_message(req.command, 0))
    poll_until(link, 1.02)
    assert link.stats.latency_s is None          # not (1.02 - 0.0) / 2
    assert link.send_ping(1.02) is not None      # the void ping no longer blocks the next
    (ping,) = blimp.receive()
    blimp.send(dialect.MAVLink_command_ack_message(ping.command, 0))
    poll_until(link, 1.06)
    assert link.stats.latency_s == pytest.approx(0.02)
    link.close()


def test_reopens_after_loss_and_not_before(dialect, blimp):
    link = Link(f"udpout:127.0.0.1:{blimp.port}", 2, loss_timeout_s=3.0, retry_s=2.0,
                dialect=dialect)
    assert link.needs_reopen(0.0)       # never opened
    link.open(0.0)
    link.send_heartbeat()
    blimp.receive()
    blimp.send(blimp.state())
    poll_until(link, 1.0)
    assert not link.needs_reopen(3.5)   # heard at 1.0: not lost yet
    assert link.needs_reopen(4.5)       # silent for 3.5 s: lost
    link.open(4.5)
    assert not link.needs_reopen(5.0)   # retry interval
    link.close()


def test_dead_endpoint_never_blocks(dialect):
    # nothing listens there: sends go nowhere, polls return at once
    link = Link("udpout:127.0.0.1:9", 2, dialect=dialect)
    link.open(0.0)
    for _ in range(100):
        link.send_heartbeat()
        assert link.poll(0.0) == []
    assert not link.alive(5.0)
    link.close()
