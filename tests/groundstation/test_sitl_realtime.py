"""DESIGN.md contract 4 in real time: `blimp-sitl run` serves each simulated blimp as a UDP
MAVLink endpoint and an MJPEG camera, and the ground station reaches them exactly as it would
real Wi-Fi blimps (GroundStation with its Link and CameraReader, as `blimp-gs fly --sitl N`)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time

import pytest

from groundstation.config import sitl_config
from groundstation.swarm import Role
from tests.conftest import free_port_base, sitl_missing

MISSING = sitl_missing("sitl.cli")


@pytest.mark.slow
@pytest.mark.skipif(bool(MISSING), reason=MISSING or "ready")
def test_fly_sitl_over_udp_and_mjpeg(tmp_path):
    from groundstation.app import GroundStation

    MAV_BASE, VIDEO_BASE = free_port_base(2), free_port_base(2)  # noqa: N806
    sim = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--blimps", "2", "--scenario", "line",
         "--livery", "tinted", "--duration", "30", "--mavlink-port-base", str(MAV_BASE),
         "--video-port-base", str(VIDEO_BASE)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # wait until it prints its endpoints (it serves from then on)
        end = time.monotonic() + 30
        banner = ""
        while "Ctrl-C" not in banner and time.monotonic() < end and sim.poll() is None:
            banner += sim.stdout.readline()
        assert "Ctrl-C" in banner, banner
        cfg = sitl_config(2, tinted=True, mavlink_port_base=MAV_BASE,
                          video_port_base=VIDEO_BASE)
        gs = GroundStation(cfg, log_dir=tmp_path, arm=True)
        stats = asyncio.run(gs.run(8.0))
    finally:
        sim.terminate()
        sim.wait(timeout=20)
    assert stats.errors == 0
    for sysid in (1, 2):  # telemetry from both over UDP
        assert gs.pipeline.status[sysid].telemetry is not None
        assert gs.links[sysid].stats.quality > 0.9
        assert gs.links[sysid].stats.latency_s is not None  # COMMAND_ACK round trips
    # blimp 2's MJPEG camera shows blimp 1 ahead: it follows it (frames: at least 2 s of the
    # 8 s at 30 fps, whatever the load on the machine running the simulator in real time)
    assert gs.pipeline.status[2].frames > 60
    assert gs.pipeline.swarm.role(2) is Role.FOLLOWER
    assert (tmp_path / "session.tlog").stat().st_size > 0
