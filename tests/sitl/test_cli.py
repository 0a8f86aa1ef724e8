"""`blimp-sitl run` serves each blimp like a real Wi-Fi blimp (issue 4): a plain pymavlink client
on UDP 14560+k (here a free port base) gets heartbeats from system id k and can arm it; a plain
OpenCV VideoCapture reads the MJPEG stream at 8600+k; Ctrl-C (SIGINT) shuts it down cleanly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from .conftest import needs_firmware

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from tests.conftest import free_port_base, heartbeat_then_arm

REPO = Path(__file__).resolve().parents[2]


@needs_firmware
def test_run_serves_mavlink_and_video_and_stops_on_ctrl_c():
    mav_base = free_port_base(2)
    video_base = free_port_base(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--blimps", "2", "--seed", "3",
         "--mavlink-port-base", str(mav_base), "--video-port-base", str(video_base)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        banner = [proc.stdout.readline() for _ in range(4)]
        assert f"udp:127.0.0.1:{mav_base + 2} (sysid 2)" in "".join(banner)
        assert f"http://127.0.0.1:{video_base + 2}/stream.mjpg" in "".join(banner)
        # A plain pymavlink client, no ground station of ours.
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_base + 2}", source_system=255)
        heartbeat_then_arm(conn, 2, timeout_s=10)
        conn.close()
        # A plain OpenCV client on the MJPEG stream.
        cap = cv2.VideoCapture(f"http://127.0.0.1:{video_base + 2}/stream.mjpg")
        ok, frame = cap.read()
        cap.release()
        assert ok and frame.shape == (240, 320, 3)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0
        assert "stopped after" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("argv,message", [
    (["run", "--blimps", "0"], "--blimps must be in 1..12"),   # no blimp
    (["run", "--speedup", "fast"], "speedup"),                  # not a number nor max
])
def test_run_refuses_bad_arguments(argv, message, capsys):
    from sitl.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_peers_are_addresses_that_sent_a_valid_frame(dialect):
    from sitl.cli import Peers, valid_frame

    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    beat = mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)
    broken = bytearray(beat)
    broken[-1] ^= 0xFF
    # (case, datagram, valid?)
    for case, data, valid in [
        ("heartbeat", beat, True),
        ("junk", bytes(range(40)), False),
        ("bad_crc", bytes(broken), False),
        ("truncated", beat[:-3], False),
        ("junk_then_frame", b"\x00\x01\x02" + beat, True),
    ]:
        assert valid_frame(dialect, data) is valid, case
    p = Peers(timeout_s=10.0, max_peers=2)
    p.heard_from(("gcs", 1), True, 0.0)
    p.heard_from(("junk", 2), False, 0.5)          # junk makes no peer
    p.heard_from(("other", 3), True, 1.0)
    p.heard_from(("third", 4), True, 1.5)          # full: a current peer is never displaced
    assert p.addresses(2.0) == [("gcs", 1), ("other", 3)]
    p.heard_from(("gcs", 1), True, 9.0)            # the ground station keeps talking
    assert p.addresses(11.5) == [("gcs", 1)]       # the other one went silent 10 s ago
    p.heard_from(("third", 4), True, 12.0)
    assert p.addresses(12.0) == [("gcs", 1), ("third", 4)]


@needs_firmware
def test_udp_endpoint_keeps_answering_the_ground_station_whoever_else_sends(tmp_path, dialect):
    """Issue 19, hole 4: an unsigned heartbeat every 50 ms from another address, and junk from a
    third, used to take the blimp's answers away from the ground station (it answered whoever
    sent last). Now the ground station's Link gets BLIMP_STATE at its rate throughout, the other
    MAVLink peer hears the blimp too (as on a radio), and the junk sender hears nothing."""
    import socket
    import time

    from groundstation.link import Link
    from tests.tools.sitlflight import Sitl

    sitl = Sitl(tmp_path, blimps=1, duration_s=60.0, truth=False)
    socks = []
    try:
        link = Link(f"udpout:127.0.0.1:{sitl.port(1)}", 1, dialect=dialect)
        link.open(time.monotonic())
        for _ in range(2):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            socks.append(s)
        other, junk = socks
        mav = dialect.MAVLink(None, srcSystem=254, srcComponent=190)
        t_end = time.monotonic() + 4.0
        next_beat = next_flood = 0.0
        states, heard = 0, {"other": 0, "junk": 0}
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_beat:
                link.send_heartbeat()
                next_beat = now + 0.5
            if now >= next_flood:
                other.sendto(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav),
                             ("127.0.0.1", sitl.port(1)))
                junk.sendto(bytes(range(60)), ("127.0.0.1", sitl.port(1)))
                next_flood = now + 0.05
            states += sum(m.get_type() == "BLIMP_STATE" for m in link.poll(now))
            for name, s in (("other", other), ("junk", junk)):
                try:
                    while True:
                        heard[name] += len(s.recv(65536))
                except BlockingIOError:
                    pass
            time.sleep(0.01)
        link.close()
    finally:
        for s in socks:
            s.close()
        sitl.stop()
    print(f"BLIMP_STATE at the ground station in 4 s: {states}; bytes heard: {heard}")
    # TEL_STATE_HZ 20 for 4 s (less the first heartbeat's round trip and a loaded machine)
    assert states >= 40, states
    assert heard["other"] > 0 and heard["junk"] == 0, heard
