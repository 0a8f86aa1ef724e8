"""A short real SITL flight recorded as a .tlog (issue 9 tests): `blimp-sitl run --blimps 3` in its
own process (the real firmware in the loop, UDP endpoints, ground truth CSV), and a pymavlink
ground station here that arms all three, flies blimp 1, changes a parameter of blimp 2, starves
blimp 3 of setpoints (setpoint-timeout failsafe) and switches the leader from 1 to 2. Every frame
in both directions is written with its wall-clock time (the ground station's tlog format).
"""

from __future__ import annotations

import os
import selectors
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tests.conftest import free_port_base
from tests.tools.hostflight import param_default

REPO = Path(__file__).resolve().parents[2]
GCS_SYSID, GCS_COMPID = 255, 190
BLIMPS = 3
PARAM = "TEL_SYS_HZ"                  # set on blimp 2 to its default + 1
START_TIMEOUT_S = 60.0


def build_firmware() -> None:
    """`make sitl`: the SITL build of the firmware that blimp-sitl loads."""
    from sitl.firmware import build

    build()


class Sitl:
    """`python -m sitl run` as a subprocess; its endpoints are known once it printed them."""

    def __init__(self, folder: Path, blimps: int = BLIMPS, duration_s: float = 60.0,
                 speedup: str = "1", truth: bool = True, extra: tuple[str, ...] = ()):
        self.mav_base = free_port_base(blimps)
        self.video_base = free_port_base(blimps)
        self.blimps = blimps
        cmd = [sys.executable, "-m", "sitl", "run", "--blimps", str(blimps),
               "--duration", str(duration_s), "--speedup", speedup,
               "--mavlink-port-base", str(self.mav_base),
               "--video-port-base", str(self.video_base)]
        if truth:
            cmd += ["--log", str(folder / "truth.csv")]
        cmd += list(extra)
        self.stdout_path = folder / "sitl.out"
        self._out = open(self.stdout_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._out, stderr=subprocess.STDOUT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        deadline = time.monotonic() + START_TIMEOUT_S
        while "Ctrl-C to stop" not in self.stdout_path.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"blimp-sitl did not start:\n{self.stdout_path.read_text()}")
            time.sleep(0.1)

    def port(self, sysid: int) -> int:
        return self.mav_base + sysid

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._out.close()
        return self.stdout_path.read_text()


@dataclass
class SitlFlight:
    path: Path
    truth: Path
    frames: list[tuple[int, bytes]] = field(default_factory=list)


class Gcs:
    """One UDP socket per blimp, a pymavlink encoder, every frame written to the tlog."""

    def __init__(self, dialect, sitl: Sitl, path: Path):
        self.d = dialect
        self.mav = dialect.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.sitl = sitl
        self.sel = selectors.DefaultSelector()
        self.socks = {}
        self.parsers = {}
        for k in range(1, sitl.blimps + 1):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setblocking(False)
            self.socks[k] = s
            p = dialect.MAVLink(None)
            p.robust_parsing = True
            self.parsers[k] = p
            self.sel.register(s, selectors.EVENT_READ, k)
        self.flight = SitlFlight(path, path.with_name("truth.csv"))
        self._f = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.received: list = []

    def _log(self, frame: bytes) -> None:
        t_us = time.time_ns() // 1000
        self._f.write(struct.pack(">Q", t_us) + frame)
        self.flight.frames.append((t_us, bytes(frame)))

    def send(self, sysid: int, msg) -> None:
        frame = msg.pack(self.mav)
        self._log(frame)
        self.socks[sysid].sendto(frame, ("127.0.0.1", self.sitl.port(sysid)))

    def poll(self, timeout_s: float) -> None:
        for key, _ in self.sel.select(timeout_s):
            k = key.data
            while True:
                try:
                    data = self.socks[k].recv(65536)
                except BlockingIOError:
                    break
                for m in self.parsers[k].parse_buffer(data) or []:
                    if m.get_type() != "BAD_DATA":
                        self._log(m.get_msgbuf())
                        self.received.append(m)

    def role(self, epoch: int, leader: int, pending: int = 0):
        d = self.d
        n = self.sitl.blimps
        roles = [d.BLIMP_ROLE_LEADER if k == leader else d.BLIMP_ROLE_FOLLOWER
                 for k in range(1, n + 1)] + [0] * (16 - n)
        follows = [0 if k == leader else leader for k in range(1, n + 1)] + [0] * (16 - n)
        return self.mav.blimp_swarm_role_encode(0, epoch, leader, n,
                                                list(range(1, n + 1)) + [0] * (16 - n),
                                                roles, follows, pending)

    def close(self) -> SitlFlight:
        self._f.close()
        for s in self.socks.values():
            s.close()
        return self.flight


def fly(dialect, folder: Path, seconds: float = 8.0) -> SitlFlight:
    """Timeline in seconds after the first heartbeat: arm all at 1, setpoints to 1 and 2 at
    10 Hz from 1.5 (none to 3: its setpoint timeout), TEL_SYS_HZ of blimp 2 read at 1.8 and set to
    its default + 1 at 2, leader
    switch 1 -> 2 at 5 (pending from 4.5)."""
    d = dialect
    sitl = Sitl(folder, duration_s=seconds + 60.0)
    gcs = Gcs(dialect, sitl, folder / "flight.tlog")
    try:
        t0 = time.monotonic()
        next_hb = next_sp = next_role = 0.0
        done = set()
        while (t := time.monotonic() - t0) < seconds:
            if t >= next_hb:
                next_hb += 1.0
                for k in gcs.socks:
                    gcs.send(k, gcs.mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID,
                                                         0, 0, d.MAV_STATE_ACTIVE))
            if t >= 1.0 and "arm" not in done:
                done.add("arm")
                for k in gcs.socks:
                    gcs.send(k, gcs.mav.command_long_encode(
                        k, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            if t >= 1.8 and "read" not in done:
                done.add("read")
                gcs.send(2, gcs.mav.param_request_read_encode(2, 1, PARAM.encode(), -1))
            if t >= 2.0 and "param" not in done:
                done.add("param")
                gcs.send(2, gcs.mav.param_set_encode(2, 1, PARAM.encode(),
                                                     param_default(PARAM) + 1.0,
                                                     d.MAV_PARAM_TYPE_REAL32))
            if t >= 1.5 and t >= next_sp:
                next_sp = t + 0.1
                for k in (1, 2):
                    gcs.send(k, gcs.mav.blimp_setpoint_encode(
                        int(t * 1000), k, 1, d.BLIMP_SETPOINT_MODE_OPERATOR,
                        0.03 if k == 1 else 0.0, -0.02, 0.002 if k == 1 else 0.0, 0.0, 0.0, 0))
            if t >= 3.0 and t >= next_role:
                next_role = t + 0.5
                epoch, leader, pending = ((1, 1, 0) if t < 4.5 else (1, 1, 2) if t < 5.0
                                          else (2, 2, 0))
                for k in gcs.socks:
                    gcs.send(k, gcs.role(epoch, leader, pending))
            gcs.poll(0.01)
    finally:
        flight = gcs.close()
        sitl.stop()
    return flight
