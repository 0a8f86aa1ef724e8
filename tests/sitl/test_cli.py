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
