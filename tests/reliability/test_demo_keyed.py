"""`make demo` flies a keyed swarm (issue 19, hole 5), through the functions `blimp-gs demo` runs
(groundstation/cli.py: demo_key, DemoSim, key_swarm): the swarm key is created once (mode
0600), `blimp-sitl run --wired-pty --storage` starts, the key goes in over each wired
pseudo-terminal, and the blimps then refuse an unsigned ARM from the radio and obey the ground
station's signed one. `--storage` keeps key, signing clock and parameters across a restart of
the simulator, so a frame recorded before the restart is refused as a replay after it. Real
time, real processes, the SITL firmware; pymavlink and our Link on the ground.
"""

from __future__ import annotations

import socket
import stat
import time

import mavlink_dialect
from groundstation.cli import DemoSim, demo_key, key_swarm
from groundstation.config import sitl_config
from groundstation.link import Link
from tests.conftest import free_port_base

from .conftest import needs_firmware

D = mavlink_dialect.load()


def start(tmp_path, blimps: int, mav_base: int) -> DemoSim:
    return DemoSim(blimps, tmp_path / "wired", tmp_path / "storage",
                   ["--duration", "300", "--mavlink-port-base", str(mav_base),
                    "--video-port-base", str(free_port_base(blimps))], echo=False)


def arm_message(arm: bool, sysid: int = 1):
    return D.MAVLink_command_long_message(sysid, 1, D.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)


def signed_link(key: bytes, mav_base: int, sysid: int = 1) -> Link:
    cfg = sitl_config(sysid, signing_key=key, mavlink_port_base=mav_base)
    b = cfg.blimp(sysid)
    link = Link(b.mavlink_url, sysid, cfg.gcs_sysid, cfg.signing_key, dialect=D)
    link.open(time.monotonic())
    return link


def listen(link: Link, seconds: float, send=None) -> list:
    """Everything `link` accepts in `seconds` (a heartbeat each 0.5 s); `send()` once first,
    after the blimp was heard (so that the signing clock is above the blimp's)."""
    out, end, next_beat, sent = [], time.monotonic() + seconds, 0.0, send is None
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_beat:
            link.send_heartbeat()
            next_beat = now + 0.5
        got = link.poll(now)
        out += got
        if not sent and any(m.get_signed() for m in out):
            send()
            sent = True
        time.sleep(0.01)
    return out


def acks(msgs) -> list[int]:
    return [m.result for m in msgs if m.get_type() == "COMMAND_ACK"
            and m.command == D.MAV_CMD_COMPONENT_ARM_DISARM]


def armed(msgs) -> list[int]:
    return [m.armed for m in msgs if m.get_type() == "BLIMP_STATE" and m.get_signed()]


def carries_signature(msg) -> bool:
    """The frame has a signature block (a parser without the key does not check it)."""
    return bool(msg.get_msgbuf()[2] & D.MAVLINK_IFLAG_SIGNED)


def unsigned_arm(port: int, seconds: float = 2.0, frame: bytes | None = None) -> list:
    """Someone on the radio: a heartbeat, then an ARM (unsigned, or `frame` as recorded);
    what the blimp answered to that socket (pymavlink, no key)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.1)
    mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = D.MAVLink(None)
    rx.robust_parsing = True
    try:
        s.sendto(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav), ("127.0.0.1", port))
        s.sendto(frame if frame is not None else arm_message(True).pack(mav), ("127.0.0.1", port))
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                out += rx.parse_buffer(s.recv(65536)) or []
            except TimeoutError:
                pass
        return out
    finally:
        s.close()


@needs_firmware
def test_demo_swarm_is_keyed_and_refuses_an_unsigned_arm(tmp_path):
    key_file = tmp_path / "swarm.key"
    key, created = demo_key(key_file)
    assert created and stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert demo_key(key_file) == (key, False)            # created once, then kept
    mav_base = free_port_base(2)
    sim = start(tmp_path, 2, mav_base)
    try:
        results = key_swarm(sim.wired_ports, key)
        assert [ok for ok, _ in results] == [True, True], results
        assert all("key installed" in text for _, text in results)
        # someone on the radio, unsigned: the blimp answers with heartbeats (signed), no ACK
        heard = unsigned_arm(mav_base + 1)
        assert [m for m in heard if m.get_type() == "HEARTBEAT"]
        assert [m for m in heard if m.get_type() == "COMMAND_ACK"] == []
        assert all(carries_signature(m) for m in heard)   # it signs everything it sends
        # the demo's ground station (sitl_config with the key) is obeyed
        link = signed_link(key, mav_base)
        msgs = listen(link, 3.0, send=lambda: link.send(arm_message(True)))
        link.close()
        assert acks(msgs) == [D.MAV_RESULT_ACCEPTED]
        assert armed(msgs)[-1] == 1
        assert 0 in armed(msgs)                            # disarmed until then
    finally:
        sim.stop()


@needs_firmware
def test_storage_keeps_the_key_and_refuses_a_replay_after_restart(tmp_path):
    key, _ = demo_key(tmp_path / "swarm.key")
    mav_base = free_port_base(1)
    sim = start(tmp_path, 1, mav_base)
    try:
        assert key_swarm(sim.wired_ports, key)[0][0]
        link = signed_link(key, mav_base)
        recorded = {}

        def arm_and_set():
            recorded["arm"] = link.send(arm_message(True))
            link.send(D.MAVLink_param_set_message(1, 1, b"TEL_SYS_HZ", 3.0,
                                                  D.MAV_PARAM_TYPE_REAL32))
        set_at = time.time()
        msgs = listen(link, 2.5, send=arm_and_set)
        assert acks(msgs) == [D.MAV_RESULT_ACCEPTED] and armed(msgs)[-1] == 1
        assert [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE"] == [3.0]
        link.send(arm_message(False))
        params = tmp_path / "storage" / "blimp1" / "slot0.bin"   # saved 1 s after a change
        for _ in range(20):
            if params.stat().st_mtime >= set_at:
                break
            listen(link, 0.5)
        assert params.stat().st_mtime >= set_at, "the parameters were never saved"
        link.close()
    finally:
        sim.stop()
    assert (tmp_path / "storage" / "blimp1").is_dir()
    sim = start(tmp_path, 1, mav_base)                     # the same storage, not re-keyed
    try:
        # the recorded signed ARM, replayed: refused (no ACK to the replayer, still disarmed)
        replay = unsigned_arm(mav_base + 1, frame=recorded["arm"])
        assert [m for m in replay if m.get_type() == "COMMAND_ACK"] == []
        assert any(m.get_type() == "HEARTBEAT" and carries_signature(m) for m in replay)
        assert [m for m in unsigned_arm(mav_base + 1) if m.get_type() == "COMMAND_ACK"] == []
        link = signed_link(key, mav_base)
        before = listen(link, 1.5)
        assert armed(before) and set(armed(before)) == {0}
        req = D.MAVLink_param_request_read_message(1, 1, b"TEL_SYS_HZ", -1)
        msgs = listen(link, 2.5, send=lambda: (link.send(req), link.send(arm_message(True))))
        link.close()
        assert [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE"] == [3.0]
        assert acks(msgs) == [D.MAV_RESULT_ACCEPTED] and armed(msgs)[-1] == 1
    finally:
        sim.stop()
