"""Fault injection (issue 10), each with its expected outcome: a blimp rebooted in flight rejoins as
a follower (the real GroundStation notices the restart, re-arms it, puts it back in the swarm; a
rebooted leader hands the lead on), keyed, it obeys the signed ground station again and refuses
replays of what was sent before; the serial port unplugged and plugged back (a real pseudo-
terminal between the ground station's Link and a simulated blimp): the ground station survives,
tells the operator, retries and flies the blimp again; a serial device missing at start-up
(`blimp-gs fly`) is named and retried. Simulated time, except where a real process is waited on.
"""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from dataclasses import replace
from pathlib import Path

import pytest

import mavlink_dialect
from groundstation.config import sitl_config
from groundstation.events import Rebooted, SearchEnded
from groundstation.link import Link
from groundstation.pilot import OperatorCommand, OperatorOutput
from groundstation.swarm import AlertKind, Role
from sitl.lockstep import LockstepSession
from sitl.world import World
from tests.conftest import heartbeat_then_arm
from tests.sitl.conftest import altimeter_height_m

from .conftest import Tap, needs_firmware

D = mavlink_dialect.load()
REPO = Path(__file__).resolve().parents[2]
KEY = bytes(range(1, 33))
SP_TIMEOUT_S, LINK_TIMEOUT_S = 1.0, 5.0   # firmware/params.toml FS_SP_TIMEOUT, FS_LINK_TIMEOUT
TS_HALF_MARGIN_S = 5.0                    # link.c: LINK_TS_MARGIN / 2 (10 us units)
SIGNING_EPOCH_S = 1420070400


class Sticks:
    """The operator: a constant stick command for whichever blimp leads."""

    def __init__(self, forward: float = 0.0):
        self.command = OperatorCommand(forward=forward)

    def poll(self, view) -> OperatorOutput:
        return OperatorOutput(self.command)


class Recorder(Tap):
    """A Tap that also keeps every uplink frame with the world time it was sent (the attacker's
    recording of the radio)."""

    def __init__(self, pipe, world):
        super().__init__(pipe)
        self.world = world
        self.frames: list[tuple[int, str, object, bytes]] = []   # (time_us, type, msg, bytes)
        self.rec = self.dialect.MAVLink(None)
        self.rec.robust_parsing = True

    def write(self, buf: bytes) -> int:
        for msg in self.rec.parse_buffer(bytes(buf)) or []:
            self.frames.append((self.world.time_us, msg.get_type(), msg, bytes(msg.get_msgbuf())))
        return super().write(buf)


def key_blimps(world, key: bytes = KEY) -> None:
    """SETUP_SIGNING over each blimp's wired port, as `blimp-gs keys install` does."""
    for k in world.sysids:
        mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
        stamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
        world.wired(k).write(D.MAVLink_setup_signing_message(k, 1, list(key), stamp).pack(mav))
    world.step(0.2)
    for k in world.sysids:
        world.wired(k).read()


def world_gs(world, cfg, operator=None, cameras: bool = False):
    """The real GroundStation over the World's radio pipes (each seen through a Recorder),
    clocked by the World and flown by its own schedule (sitl/lockstep.py), arming at start (as
    `blimp-gs fly --arm`). Returns (session, taps by sysid): session.run(seconds, watch, until)
    flies it, session.gs is the ground station."""
    taps = {}

    def record(pipe, sysid):
        taps[sysid] = Recorder(pipe, world)
        return taps[sysid]

    return LockstepSession(world, cfg, operator or Sticks(), transport=record,
                           cameras=cameras, arm=True), taps


def state(taps, k):
    return taps[k].latest["BLIMP_STATE"]


def true_distance_m(world, a: int, b: int) -> float:
    pa, pb = world.pose(a)["position_m"], world.pose(b)["position_m"]
    return float(math.hypot(*(pa[:2] - pb[:2])))


# ---- a blimp rebooted in flight ----------------------------------------------------------------

REJOIN = [
    # (case, blimp rebooted, leader afterwards, whom the rebooted blimp follows afterwards)
    # a follower: it searches, sees its leader again and follows it; the leader is untouched
    ("follower", 2, 1, 1),
    # the leader: the lead passes at once to the next blimp with a track of it (blimp 2), whom
    # the operator's sticks now fly; blimp 1 turns round until it sees blimp 2 and follows it
    ("leader", 1, 2, 2),
]


@needs_firmware
@pytest.mark.parametrize("case,victim,leader_after,follows_after", REJOIN,
                         ids=[c[0] for c in REJOIN])
def test_rebooted_blimp_rejoins_as_follower(case, victim, leader_after, follows_after):
    with World(2, seed=5, scenario="line", livery="tinted", radio="wifi") as world:
        cfg = sitl_config(2, tinted=True)
        flight, taps = world_gs(world, cfg, cameras=True)
        gs = flight.gs
        flight.run(12.0)
        assert gs.pipeline.swarm.role(2) is Role.FOLLOWER
        assert all(state(taps, k).armed == 1 for k in (1, 2))
        uptime_ms = state(taps, victim).time_boot_ms
        t_reboot = gs.now()
        world.reboot(victim)
        rotors_at_reboot = [float(abs(c)) for c in world.af.rotor_cmd[victim - 1]]
        seen: dict[str, float] = {}

        def watch(now, gs):
            st = taps[victim].latest["BLIMP_STATE"]
            if st.armed == 0:
                seen.setdefault("disarmed", now)
            if gs.pipeline.reboots.get(victim):
                seen.setdefault("noticed", now)
            if "noticed" in seen and st.armed == 1:
                seen.setdefault("rearmed", now)
            if "rearmed" in seen and gs.pipeline.swarm.role(victim) is Role.FOLLOWER:
                seen.setdefault("following", now)

        flight.run(25.0, watch)
        swarm = gs.pipeline.swarm
        after = {k: state(taps, k) for k in (1, 2)}
        d_m = true_distance_m(world, 1, 2)
        alerts = gs.pipeline.alerts(gs.now())
    rel = {k: round(v - t_reboot, 2) for k, v in seen.items()}
    print(f"{case}: blimp {victim} rebooted at {t_reboot:.2f} s (uptime {uptime_ms} ms): {rel}; "
          f"leader {swarm.leader}, blimp {victim} follows {swarm.follows(victim)}; distance "
          f"{d_m:.2f} m; events {gs.notices}; swarm log {swarm.log_lines()[-4:]}")
    # its rotors stopped at once, it came up disarmed, the ground station noticed within a
    # telemetry period or two and re-armed it within a second or two
    assert rotors_at_reboot == [0.0] * 4
    assert rel["disarmed"] <= 0.1 and rel["noticed"] <= 0.2
    assert rel["rearmed"] - rel["noticed"] <= 2.0
    assert gs.pipeline.reboots == {victim: 1}
    assert any(f"blimp {victim} rebooted in flight" in e for e in gs.notices)
    assert any(isinstance(e, Rebooted) and e.blimp == victim for e in swarm.events)
    # it searched (the swarm log: put back SEARCHING, then found its target), then follows whom
    # it should; the lead is where it should be
    events = list(swarm.events)
    i = next(i for i, e in enumerate(events) if isinstance(e, Rebooted) and e.blimp == victim
             and e.searching_for)
    assert any(isinstance(e, SearchEnded) and (e.blimp, e.target) == (victim, follows_after)
               for e in events[i + 1:])
    assert "following" in seen
    assert swarm.leader == leader_after and swarm.follows(victim) == follows_after
    assert swarm.role(victim) is Role.FOLLOWER
    assert not [a for a in alerts if a.kind in (AlertKind.REBOOTED, AlertKind.LOST_LEADER)]
    # both fly: the leader on the operator's sticks, the rebooted one in FOLLOWER, in formation
    assert after[leader_after].mode == D.BLIMP_SETPOINT_MODE_OPERATOR
    assert after[victim].mode == D.BLIMP_SETPOINT_MODE_FOLLOWER
    assert all(after[k].armed == 1 and after[k].failsafe == 0 for k in (1, 2))
    assert 1.2 < d_m < 2.5          # centre to centre; the follower's camera is 0.41 m ahead


def replay(world, k: int, frames: list[bytes], seconds: float) -> list:
    """The attacker sends `frames` to blimp k, at most 800 bytes per 10 ms (what its serial
    buffer takes), while the ground station is silent, for `seconds`; returns the blimp's
    BLIMP_STATEs meanwhile."""
    out, queue = [], list(frames)
    end = world.time_us + int(seconds * 1e6)
    while world.time_us < end:
        burst = b""
        while queue and len(burst) + len(queue[0]) <= 800:
            burst += queue.pop(0)
        if burst:
            world.link(k).write(burst)
        world.step(0.01)
        out += [m for m in DOWN.parse_buffer(world.link(k).read()) or []
                if m.get_type() == "BLIMP_STATE"]
    assert not queue, "replay did not fit in the time given"
    return out


DOWN = D.MAVLink(None)       # reads the blimp's (signed) telemetry without checking it
DOWN.robust_parsing = True


REPLAYS = [
    # (case, which recorded frames the attacker replays right after the reboot)
    # everything the ground station signed more than half the timestamp margin before the
    # reboot, arm commands included: below the floor the blimp stored, all refused
    pytest.param("older_frames", "old", id="older_frames"),
    # the last seconds before it: the blimp stored its timestamp up to half a margin (5 s)
    # behind the one in use, so after a boot it refuses up to half a margin above the stored one
    pytest.param("last_seconds", "recent", id="last_seconds"),
]


@needs_firmware
@pytest.mark.parametrize("case,which", REPLAYS)
def test_rebooted_keyed_blimp_obeys_its_ground_station_and_refuses_replays(case, which):
    with World(1, seed=9, scenario="line", cameras=False, radio="ideal") as world:
        key_blimps(world)
        cfg = sitl_config(1, signing_key=KEY)
        flight, taps = world_gs(world, cfg)
        gs = flight.gs
        flight.run(14.2)
        gs.send_arm(1, True)                      # the operator presses arm once more
        flight.run(0.5)
        before = state(taps, 1)
        assert before.armed == 1 and before.mode == D.BLIMP_SETPOINT_MODE_OPERATOR
        t_reboot = world.time_us
        recorded = [f for f in taps[1].frames if (
            f[0] < t_reboot - (TS_HALF_MARGIN_S + 0.5) * 1e6 if which == "old"
            else f[0] >= t_reboot - 0.6e6)]
        arms = [f for f in recorded if f[1] == "COMMAND_LONG" and f[2].command == 400]
        setpoints = [f for f in recorded if f[1] == "BLIMP_SETPOINT"]
        assert arms and len(setpoints) >= 10
        # what the ground station sent in its last tick is still on the radio: it arrives after
        # the reboot, inside the refused half margin, and is refused too
        in_flight = sum(1 for f in taps[1].frames if f[0] >= t_reboot and f[1] == "BLIMP_SETPOINT")
        world.reboot(1)
        # the attacker replays them before the ground station says anything; an unsigned arm too
        attacker = D.MAVLink(None, srcSystem=255, srcComponent=190)
        unsigned_arm = bytes(D.MAVLink_command_long_message(
            1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0).pack(attacker))
        n = len(recorded)
        states = replay(world, 1, [f[3] for f in recorded] + [unsigned_arm], 1.0)
        print(f"{case}: replayed {n} frames ({len(arms)} arm commands, {len(setpoints)} "
              f"setpoints) after the reboot; armed {[s.armed for s in states][-3:]}, "
              f"setpoints rejected {states[-1].setpoints_rejected}")
        # none obeyed: it stays disarmed in HOLD; every replayed setpoint is refused, counted
        assert all(s.armed == 0 and s.mode == D.BLIMP_SETPOINT_MODE_HOLD for s in states)
        assert states[-1].setpoints_rejected == len(setpoints) + in_flight
        # then the ground station: it notices the reboot, re-arms it, and its signed setpoints
        # (timestamps still rising) are obeyed again
        sent_before = sum(1 for f in taps[1].frames if f[1] == "BLIMP_SETPOINT")
        flight.run(3.0)
        after = state(taps, 1)
        sent = sum(1 for f in taps[1].frames if f[1] == "BLIMP_SETPOINT") - sent_before
    print(f"{case}: after the ground station: armed {after.armed}, mode {after.mode}, its "
          f"{sent} setpoints: {after.setpoints_rejected - len(setpoints)} refused; {gs.notices}")
    assert gs.pipeline.reboots == {1: 1}
    assert after.armed == 1 and after.mode == D.BLIMP_SETPOINT_MODE_OPERATOR
    assert sent > 40
    assert after.setpoints_rejected - len(setpoints) <= 2   # at most the ones in flight


# ---- the serial port unplugged -----------------------------------------------------------------

class PtyBridge:
    """A USB-serial adapter on a pseudo-terminal: `path` (a symlink standing for /dev/ttyUSB0)
    leads to the pty whose other end carries the bytes of blimp k's radio pipe in the World.
    unplug() closes it and removes the path (reads and writes on it then fail, as on a real
    unplug); plug() makes a fresh pty at the same path. The blimp-side bytes of what it reads
    are kept (uplink parse) and its BLIMP_STATEs are recorded with their world time."""

    def __init__(self, world, k: int, path: Path):
        self.world, self.k, self.path = world, k, path
        self.master = self.slave = None
        self.up = D.MAVLink(None)
        self.up.robust_parsing = True
        self.down = D.MAVLink(None)
        self.down.robust_parsing = True
        self.uplink: list[tuple[int, str]] = []
        self.states: list[tuple[float, object]] = []
        self.plug()

    def plug(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)          # no echo, no line editing before the user configures it
        os.set_blocking(self.master, False)
        os.symlink(os.ttyname(self.slave), self.path)

    def unplug(self) -> None:
        os.close(self.master)
        os.close(self.slave)
        self.master = self.slave = None
        self.path.unlink()

    @property
    def plugged(self) -> bool:
        return self.master is not None

    def pump(self) -> None:
        data = self.world.link(self.k).read()            # the blimp's radio, always draining
        for m in self.down.parse_buffer(data) or []:
            if m.get_type() == "BLIMP_STATE":
                self.states.append((self.world.time_us * 1e-6, m))
        if not self.plugged:
            return
        if data:
            try:
                os.write(self.master, data)
            except BlockingIOError:
                pass                                     # nobody reads: the adapter drops it
        while select.select([self.master], [], [], 0)[0]:
            try:
                up = os.read(self.master, 4096)
            except (BlockingIOError, OSError):
                break
            if not up:
                break
            self.world.link(self.k).write(up)
            for m in self.up.parse_buffer(up) or []:
                self.uplink.append((self.world.time_us, m.get_type()))

    def close(self) -> None:
        if self.plugged:
            self.unplug()


OUTAGES = [
    # (case, unplugged for [s] of simulated time, what the blimp does meanwhile)
    # shorter than FS_LINK_TIMEOUT: HOLD after FS_SP_TIMEOUT, no link-loss failsafe
    ("short", 3.0, "hold"),
    # longer: HOLD, then LINK_LOST at FS_LINK_TIMEOUT and it descends (still armed: it has not
    # reached the floor), until the ground station flies it again
    ("long", 8.0, "descend"),
]


@needs_firmware
@pytest.mark.parametrize("case,outage_s,meanwhile", OUTAGES, ids=[o[0] for o in OUTAGES])
def test_serial_port_unplugged_then_back_reconnects(tmp_path, case, outage_s, meanwhile):
    with World(1, seed=21, scenario="line", cameras=False, radio="ideal") as world:
        port = tmp_path / "ttyUSB0"
        bridge = PtyBridge(world, 1, port)
        cfg = sitl_config(1)
        cfg = replace(cfg, blimps=tuple(replace(b, mavlink_url=f"{port},57600")
                                        for b in cfg.blimps))
        flight = LockstepSession(world, cfg, Sticks(), cameras=False, arm=True,
                                 links={1: Link(cfg.blimps[0].mavlink_url, 1, cfg.gcs_sysid)})
        flight.pumps.append(bridge.pump)
        gs = flight.gs
        link = gs.links[1]
        assert link.serial and link.transport is None
        try:
            flight.run(8.0)
            tel = gs.pipeline.status[1].telemetry
            assert link.stats.connected and tel.armed and tel.mode == D.BLIMP_SETPOINT_MODE_OPERATOR
            assert link.opens == 1 and link.stats.reconnects == 0
            h0 = float(altimeter_height_m(world)[0])
            t_unplug = gs.now()
            bridge.unplug()
            marks: dict[str, float] = {}
            texts: list[str] = []             # the LINK_LOST alert's texts, in order

            def during(now, gs):
                if not link.stats.connected:
                    marks.setdefault("disconnected", now)
                kinds = {a.kind: a.text for a in gs.pipeline.alerts(now)}
                if AlertKind.LINK_LOST in kinds:
                    marks.setdefault("alert", now)
                    if kinds[AlertKind.LINK_LOST] not in texts:
                        texts.append(kinds[AlertKind.LINK_LOST])

            flight.run(outage_s, during)
            failures = link.stats.open_failures
            h_out = float(altimeter_height_m(world)[0])
            bridge.plug()
            t_plug = gs.now()
            reopened = flight.run(5.0, until=lambda now, gs: link.stats.reconnects > 0)
            flight.run(0.5)
            tel_back = gs.pipeline.status[1].telemetry
            flight.run(3.0)
            tel_end = gs.pipeline.status[1].telemetry
            alerts = [a for a in gs.pipeline.alerts(gs.now()) if a.kind is AlertKind.LINK_LOST]
        finally:
            bridge.close()
    out = [(t - t_unplug, m) for t, m in bridge.states if t_unplug < t < t_plug]
    t_hold = next(t for t, m in out if m.failsafe & D.BLIMP_FAILSAFE_SETPOINT_TIMEOUT)
    lost = [t for t, m in out if m.failsafe & D.BLIMP_FAILSAFE_LINK_LOST]
    lost_text = f"+{lost[0]:.2f} s" if lost else "never"
    print(f"{case}: unplugged {outage_s} s at {t_unplug:.2f} s: link down after "
          f"{marks['disconnected'] - t_unplug:.2f} s, alerts {texts}; "
          f"{failures} failed opens; blimp HOLD at +{t_hold:.2f} s, LINK_LOST at "
          f"{lost_text}, height {h0:.2f} -> {h_out:.2f} m; "
          f"plugged back: reopened after {reopened - t_plug:.2f} s (retry_s {link.retry_s}); "
          f"reconnects {link.stats.reconnects}; events {gs.notices}")
    # the ground station noticed at its next read, said why, and kept trying every retry_s
    assert marks["disconnected"] - t_unplug <= 0.02
    assert marks["alert"] - t_unplug <= 0.02
    assert texts[0].startswith(f"blimp 1: no telemetry (serial port {port} gone")
    assert texts[1:] == [f"blimp 1: no telemetry (cannot open serial port {port}: No such file "
                         f"or directory)"]
    assert any(f"serial port {port} gone" in e and "retrying every 2 s" in e for e in gs.notices)
    assert failures >= int(outage_s / link.retry_s) - 1
    # the blimp held on its firmware timers, and descended only after FS_LINK_TIMEOUT
    assert SP_TIMEOUT_S <= t_hold <= SP_TIMEOUT_S + 0.2
    if meanwhile == "hold":
        assert not lost and abs(h_out - h0) < 0.15
    else:
        assert LINK_TIMEOUT_S <= lost[0] <= LINK_TIMEOUT_S + 0.2 and h_out < h0 - 0.1
    # back: reopened within retry_s (plus a tick), counted, telemetry again, flown again
    assert reopened - t_plug <= link.retry_s + 0.02
    assert link.stats.reconnects == 1 and link.stats.connected and link.last_error is None
    assert any("open again" in e for e in gs.notices)
    assert tel_back.t_s > reopened
    assert tel_end.armed and tel_end.mode == D.BLIMP_SETPOINT_MODE_OPERATOR
    assert tel_end.failsafe == 0
    assert not alerts


def test_missing_serial_device_at_start_is_named_and_retried(tmp_path):
    """`blimp-gs fly` with a swarm file naming a serial device that is not there: it says so
    (naming the device), keeps running and retrying, and opens the device once it appears."""
    port = tmp_path / "ttyUSB7"
    swarm = tmp_path / "swarm.toml"
    swarm.write_text(f"""[[blimp]]
sysid = 1
mavlink = "{port},57600"
camera = "{tmp_path / 'no-camera.mjpg'}"
[blimp.identity]
hue_range = [174, 6]
""")
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation.cli", "fly", "--swarm", str(swarm), "--duration",
         "30", "--log-dir", str(tmp_path / "logs")], cwd=REPO, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    master = slave = None
    try:
        err_lines: list[str] = []

        def wait_line(pred, timeout_s: float) -> str | None:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline and proc.poll() is None:
                if select.select([proc.stderr], [], [], 0.2)[0]:
                    line = proc.stderr.readline()
                    err_lines.append(line)
                    if pred(line):
                        return line
            return None

        said = wait_line(lambda s: "cannot open serial port" in s, 20.0)
        assert said is not None, err_lines
        assert str(port) in said and "retrying every 2 s" in said
        assert proc.poll() is None                                # still running
        master, slave = os.openpty()
        tty.setraw(slave)
        os.symlink(os.ttyname(slave), port)                       # the adapter is plugged in
        back = wait_line(lambda s: "open again" in s, 20.0)
        assert back is not None, err_lines
        # it talks MAVLink on it: its GCS heartbeat arrives on the other end
        mav = D.MAVLink(None)
        mav.robust_parsing = True
        beat = None
        deadline = time.monotonic() + 10.0
        while beat is None and time.monotonic() < deadline:
            if select.select([master], [], [], 0.2)[0]:
                for m in mav.parse_buffer(os.read(master, 4096)) or []:
                    if m.get_type() == "HEARTBEAT" and m.type == D.MAV_TYPE_GCS:
                        beat = m
        assert beat is not None and beat.get_srcSystem() == 255
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        print(f"stderr: {said.strip()!r} ... {back.strip()!r}; stdout tail {out[-200:]!r}")
        assert proc.returncode == 0
        assert "Traceback" not in "".join(err_lines) + err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for fd in (master, slave):
            if fd is not None:
                os.close(fd)


def test_serial_write_never_blocks_on_a_stuck_device(tmp_path):
    """A serial device that takes no more bytes (nobody reads the other end, a radio stuck in
    flow control) must not stall the ground station's loop: what does not fit is dropped and
    counted, and the link stays up."""
    port = tmp_path / "ttyUSB1"
    master, slave = os.openpty()
    tty.setraw(slave)
    os.symlink(os.ttyname(slave), port)
    link = Link(f"{port},57600", 1)
    done = threading.Event()

    def flood() -> None:
        for _ in range(20_000):          # about 420 KB of heartbeats, far beyond a pty buffer
            link.send_heartbeat()
        done.set()

    try:
        link.open(0.0)
        worker = threading.Thread(target=flood, daemon=True)
        worker.start()
        worker.join(60.0)                 # a deadline for the event, not a measured duration
        print(f"sent {link.stats.tx_messages}, not taken {link.stats.tx_failed}, "
              f"{getattr(link.transport, 'dropped_bytes', '?')} bytes dropped")
        assert done.is_set(), "a write blocked on the stuck device"
        assert link.stats.connected and link.last_error is None
        assert link.stats.tx_messages > 0 and link.stats.tx_failed > 0
        assert link.stats.tx_messages + link.stats.tx_failed == 20_000
    finally:
        link.close()
        os.close(master)
        os.close(slave)


# ---- the wired port of `blimp-sitl run` ------------------------------------------------------

@needs_firmware
def test_sitl_run_serves_the_wired_port_on_a_pty(tmp_path):
    """`blimp-sitl run --wired-pty DIR`: pymavlink opens DIR/blimp2 as a serial device and talks
    to blimp 2 (heartbeat, arm), and `blimp-gs keys install` sets a key over it, the trusted
    port a keyed blimp requires."""
    from pymavlink import mavutil

    from groundstation.cli import main as gs_main
    from tests.conftest import free_port_base

    folder = tmp_path / "wired"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--blimps", "2", "--seed", "4", "--duration",
         "120", "--wired-pty", str(folder), "--mavlink-port-base", str(free_port_base(2)),
         "--video-port-base", str(free_port_base(2))],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    conn = None
    try:
        banner = [proc.stdout.readline() for _ in range(6)]
        assert f"blimp 2: wired serial {folder / 'blimp2'}" in "".join(banner), banner
        conn = mavutil.mavlink_connection(str(folder / "blimp2"), baud=57600, source_system=255)
        heartbeat_then_arm(conn, 2, timeout_s=20)
        conn.close()
        conn = None
        key = tmp_path / "swarm.key"
        assert gs_main(["keys", "new", str(key)]) == 0
        assert gs_main(["keys", "install", str(key), "--port", f"{folder / 'blimp2'},57600",
                        "--timeout", "20"]) == 0
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0 and "stopped after" in out
        assert not (folder / "blimp2").exists()                  # removed at exit
    finally:
        if conn is not None:
            conn.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


# ---- the swarm's side of a reboot, without the simulator ---------------------------------------

def test_swarm_rejoin_hands_the_lead_to_the_next_blimp_that_tracks_the_old_leader():
    from groundstation.swarm import Swarm

    s = Swarm((1, 2, 3), 1)
    s.tick(1.0, lambda o, g: True)                       # 2 and 3 follow 1
    s.request_switch(2, 2.0)                              # a switch to 2 is pending
    tracks = {(3, 1)}                                     # only 3 still has a track of 1
    assert s.rejoin(1, 3.0, lambda o, g: (o, g) in tracks) == 3
    assert s.leader == 3 and s.pending == 0 and s.s.epoch == 1
    assert (s.role(1), s.follows(1)) == (Role.SEARCHING, 3)
    assert (s.role(2), s.follows(2)) == (Role.SEARCHING, 3)
    assert [a.text for a in s.alerts() if a.kind is AlertKind.REBOOTED] == [
        "blimp 1 rebooted in flight: blimp 3 leads now; blimp 1 rejoins as a follower"]
    s.tick(3.1, lambda o, g: g == 3)                      # both see the new leader
    assert s.role(1) is Role.FOLLOWER and s.role(2) is Role.FOLLOWER
    assert not s.alerts()
    # nobody tracks it: simply the next in the swarm order
    assert Swarm((1, 2, 3), 2).rejoin(2, 0.0, lambda o, g: False) == 3


def test_swarm_rejoin_of_a_follower_searches_and_keeps_its_target():
    from groundstation.swarm import Swarm

    s = Swarm((1, 2, 3), 1)
    s.tick(1.0, lambda o, g: True)
    assert s.rejoin(3, 2.0) == 1
    assert s.leader == 1 and (s.role(3), s.follows(3)) == (Role.SEARCHING, 1)
    assert s.role(2) is Role.FOLLOWER                      # the others are untouched
    s.tick(2.1, lambda o, g: o != 3)                       # it does not see 1 yet
    assert s.role(3) is Role.SEARCHING and [a.kind for a in s.alerts()] == [AlertKind.REBOOTED]
    s.tick(2.5, lambda o, g: True)
    assert s.role(3) is Role.FOLLOWER and not s.alerts()
    with pytest.raises(ValueError, match=r"blimp 9 is not in the swarm \(1, 2, 3\)"):
        s.rejoin(9, 3.0)


@needs_firmware
def test_world_reboot_refuses_an_unknown_blimp():
    with World(2, seed=1, cameras=False) as world, \
            pytest.raises(ValueError, match=r"no blimp with system id 99; this world has 1\.\.2"):
        world.reboot(99)
    with World(1, seed=1, cameras=False, firmware=False) as world, \
            pytest.raises(RuntimeError, match="firmware=False"):
        world.reboot(1)
