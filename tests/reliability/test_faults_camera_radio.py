"""Fault injection in SITL (issue 10): one follower's camera stopped or frozen mid-flight, and a
radio with 30 % frame loss and 300 ms latency. Each flight is the real firmware in the
simulator's World with the real ground-station Pipeline and Links in lockstep
(sitl.lockstep), cameras on, tinted livery; the scripted pilot flies the leader round a
racetrack and two followers fly by camera alone. Each faulted flight is compared with the
no-fault flight of the same seed. Times are simulated.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass, field

import pytest

from groundstation.config import sitl_config
from groundstation.control import SetpointMode
from groundstation.pilot import PilotParams, ScriptedPilot
from groundstation.swarm import AlertKind, Role
from groundstation.ui.state import StateBuilder
from sitl.lockstep import LockstepSession
from sitl.params import RADIO_PRESETS
from sitl.world import World

from .conftest import Tap, needs_firmware

pytestmark = needs_firmware

SEED = 1
FLIGHT_S = 40.0
SETTLE_S = 5.0          # the formation forms (the vee start: each follower sees the leader)
ARM_REPEAT_S = 10.0     # the arm command is repeated each second this long (a lossy radio)
D_SP_M = sitl_config(3).formation.d_setpoint_m
# A racetrack in the 12 m x 8 m room (as tests/groundstation/test_sitl_flight.py).
COURSE = [(9.0, 4.0), (10.0, 5.0), (9.0, 6.5), (4.0, 6.5), (3.0, 5.0), (4.0, 3.5), (9.0, 3.5)]
LOSSY = dataclasses.replace(RADIO_PRESETS["wifi"], name="wifi-lossy", loss=0.30, latency_s=0.300)


@dataclass
class Flight:
    """What one lockstep flight leaves for the checks."""
    samples: list = field(default_factory=list)
    alerts: list = field(default_factory=list)        # (t_s, kind, sysid) of every raised alert
    setpoints: dict = field(default_factory=dict)      # sysid -> [(t_s, Setpoint)] sent
    failsafe_bits: dict = field(default_factory=dict)  # sysid -> OR of every BLIMP_STATE's bits
    rejected: dict = field(default_factory=dict)       # sysid -> last setpoints_rejected
    states: dict = field(default_factory=dict)         # sysid -> BLIMP_STATEs received
    armed: dict = field(default_factory=dict)          # sysid -> last BLIMP_STATE.armed
    armed_at: dict = field(default_factory=dict)       # sysid -> time of the first armed state
    link: dict = field(default_factory=dict)           # sysid -> LinkStats at the end
    ui: dict = field(default_factory=dict)             # t_s -> the UI's state JSON then
    final_alerts: list = field(default_factory=list)   # (kind, sysid) standing at the end
    collisions: list = field(default_factory=list)


def fly(radio=None, camera_faults=(), seconds: float = FLIGHT_S, ui_at=(), seed: int = SEED,
        cfg=None) -> Flight:
    """The formation flight: `camera_faults` is [(t_s, sysid, mode)] applied at those times;
    the UI's state JSON is built at the times in `ui_at` and at the end."""
    cfg = cfg or sitl_config(3, tinted=True)
    pilot = ScriptedPilot(COURSE * 3, params=PilotParams(cruise=0.35))
    out = Flight()
    faults = sorted(camera_faults)
    looks = sorted(ui_at)
    with World(3, seed=seed, scenario="vee", livery="tinted", radio=radio) as world:
        def watcher(sysid):
            def see(msg):
                if msg.get_type() == "BLIMP_STATE" and msg.get_srcSystem() == sysid:
                    out.states[sysid] = out.states.get(sysid, 0) + 1
                    out.rejected[sysid] = int(msg.setpoints_rejected)
                    out.armed[sysid] = bool(msg.armed)
                    if msg.armed and sysid not in out.armed_at:
                        out.armed_at[sysid] = world.time_us * 1e-6
                    if msg.failsafe:
                        out.failsafe_bits[sysid] = out.failsafe_bits.get(sysid, 0) | msg.failsafe
                return None                   # pass every message on unchanged
            return see

        # the ground station arms each blimp as `blimp-gs fly --arm` does (its own schedule)
        session = LockstepSession(world, cfg, pilot,
                                  transport=lambda pipe, sysid: Tap(pipe, rewrite=watcher(sysid)))
        raised: set = set()
        n_seen = 0
        while session.now_s < seconds - 1e-9:
            while faults and faults[0][0] <= session.now_s + 1e-9:
                _, sysid, mode = faults.pop(0)
                world.camera_fault(sysid, mode)
            session.tick()
            if len(session.samples) > n_seen:  # a control step ran: look as the operator does
                n_seen = len(session.samples)
                now = session.now_s
                current = {(a.kind, a.sysid) for a in session.pipeline.alerts(now)}
                out.alerts += [(now, k, s) for k, s in sorted(current - raised,
                                                             key=lambda x: (x[0].value, x[1]))]
                raised = current
                for sysid, sp in session.setpoints.items():
                    out.setpoints.setdefault(sysid, []).append((now, sp))
                if looks and now >= looks[0]:
                    out.ui[looks.pop(0)] = StateBuilder(session.gs, {}).build(now)
        out.samples = session.samples
        out.link = {s: dataclasses.replace(link.stats) for s, link in session.links.items()}
        out.ui["end"] = StateBuilder(session.gs, {}).build(session.now_s)
        out.final_alerts = sorted((a.kind.value, a.sysid)
                                  for a in session.pipeline.alerts(session.now_s))
        out.collisions = [c for c in world.collisions if c.other.startswith("blimp")]
    return out


def rms(values) -> float:
    values = list(values)
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


def distance_rms(flight: Flight, sysid: int, t0: float, t1: float = math.inf) -> float:
    """RMS of follower sysid's true distance error over [t0, t1)."""
    return rms(s.true_m[sysid] - D_SP_M for s in flight.samples
               if t0 <= s.t_s < t1 and sysid in s.true_m)


def invalid_s(flight: Flight, sysid: int, t0: float = 0.0, t1: float = math.inf) -> float:
    """Time in [t0, t1) during which follower sysid had no valid track of whom it follows."""
    period = 1.0 / sitl_config(3).formation.control_rate_hz
    return period * sum(1 for s in flight.samples
                        if t0 <= s.t_s < t1 and not s.valid.get(sysid, False))


def searching_setpoint(sp, cfg) -> bool:
    """The ground station's SEARCHING setpoint: rotate in place, no forward force, level."""
    return (sp.mode is SetpointMode.FOLLOWER and sp.force_x_n == 0.0 and sp.pitch_rad == 0.0
            and abs(sp.torque_z_nm) == cfg.gains.search_torque_nm)


@pytest.fixture(scope="module")
def baseline() -> Flight:
    return fly()


# ---- the camera hook (no firmware, no ground station) ------------------------------------------

def test_camera_fault_refuses_an_unknown_mode_or_blimp():
    with World(2, seed=SEED, firmware=False) as world:
        with pytest.raises(ValueError, match="unknown camera fault 'blink'"):
            world.camera_fault(1, "blink")
        with pytest.raises(ValueError, match="no blimp with system id 3"):
            world.camera_fault(3, "stop")
        with pytest.raises(ValueError, match="no blimp with system id 0"):
            world.camera_fault(0, None)
    with World(1, seed=SEED, firmware=False, cameras=False) as world, \
            pytest.raises(RuntimeError, match="cameras=False"):
        world.camera_fault(1, "stop")


def test_camera_fault_stops_or_freezes_one_camera_only():
    """freeze: the same bytes at every frame time; stop: no frame (None); None: live again. The
    other camera's frames stay those of the world without a fault (same noise draws)."""
    def frames(world, k):
        frame, t_us = world.camera_frame(k)
        return None if frame is None else frame.copy(), t_us

    with World(2, seed=SEED, scenario="vee", firmware=False) as clean, \
            World(2, seed=SEED, scenario="vee", firmware=False) as world:
        for w in (clean, world):
            w.step(0.2)
        world.camera_fault(2, "freeze")
        frozen, t_frozen = frames(world, 2)
        for mode, step_s in (("freeze", 0.1), ("freeze", 0.1), ("stop", 0.1), (None, 0.1)):
            world.camera_fault(2, mode)
            for w in (clean, world):
                w.step(step_s)
            frame, t_us = frames(world, 2)
            assert t_us > t_frozen                       # frame times go on
            if mode == "freeze":
                assert frame.tobytes() == frozen.tobytes()
            elif mode == "stop":
                assert frame is None
            else:
                assert frame.tobytes() != frozen.tobytes()
            assert frames(world, 1)[0].tobytes() == frames(clean, 1)[0].tobytes()


def test_repeated_frames_show_nothing_and_raise_camera_frozen():
    """The Pipeline's frozen-camera check on the simulator's frames: a byte-identical frame
    carries no detection (the track ages out after bridge_s), a run of them longer than
    CAMERA_FROZEN_S is a CAMERA_FROZEN alert naming the blimp, a live frame ends both."""
    from groundstation.app import CAMERA_FROZEN_S, Pipeline

    cfg = sitl_config(3, tinted=True)
    pipe = Pipeline(cfg)
    with World(3, seed=SEED, scenario="vee", livery="tinted", firmware=False) as world:
        world.step(0.2)
        t0 = world.frame_time_us * 1e-6
        frame = world.camera_frame(2)[0].copy()
        assert [d.sysid for d in pipe.on_frame(2, t0, frame)] == [1]   # it sees the leader
        frozen = []
        for k in range(1, 46):                                          # 1.5 s at 30 fps
            t = t0 + k / 30.0
            assert pipe.on_frame(2, t, frame.copy()) == []
            frozen.append((t, {(a.kind, a.sysid) for a in pipe.alerts(t)}))
        raised = [t for t, kinds in frozen if (AlertKind.CAMERA_FROZEN, 2) in kinds]
        assert raised and raised[0] - t0 == pytest.approx(CAMERA_FROZEN_S, abs=1 / 30 + 1e-6)
        assert all(kinds <= {(AlertKind.CAMERA_FROZEN, 2)} for _, kinds in frozen)
        assert not pipe.estimate(2, 1, frozen[-1][0]).valid             # no stale track
        world.step(0.05)
        t = frozen[-1][0] + 1 / 30.0
        assert [d.sysid for d in pipe.on_frame(2, t, world.camera_frame(2)[0])] == [1]
        assert pipe.estimate(2, 1, t).valid
        assert not any(a.kind is AlertKind.CAMERA_FROZEN for a in pipe.alerts(t))


# ---- one follower's camera stops or freezes in flight -----------------------------------------

FAULT_T0, FAULT_T1 = 15.0, 25.0     # blimp 3's camera fails at FAULT_T0 and works from FAULT_T1
CAMERA_CASES = [
    # (mode, the alert the operator gets, its delay after the last live frame [s])
    ("stop", AlertKind.CAMERA_LOST, 2.0),      # groundstation.app.CAMERA_LOST_S
    ("freeze", AlertKind.CAMERA_FROZEN, 1.0),  # groundstation.app.CAMERA_FROZEN_S
]


@pytest.mark.parametrize("mode,kind,alert_after_s", CAMERA_CASES, ids=[c[0] for c in CAMERA_CASES])
def test_follower_camera_fault_it_searches_operator_alerted_rest_keep_formation(
        baseline, mode, kind, alert_after_s):
    """Blimp 3's camera stops (no frames) or freezes (the same image at 30 fps) from 15 s to
    25 s of a 40 s formation flight. Expected: its track of the leader goes invalid
    track_bridge_s (1 s) after the last live frame and it gets the SEARCHING setpoint (rotate in
    place) until it sees the leader again; the operator gets one alert naming blimp 3
    (CAMERA_LOST 2 s after the last frame, or CAMERA_FROZEN after 1 s of identical frames), shown
    on the UI; when the camera is back, it re-acquires and the alert clears. Blimp 2 keeps a
    valid track of its leader and follows it the whole time. Measured (seed 1): track invalid
    at 16.05 s, alert at 17.05 s (stop) / 16.05 s (freeze), re-acquired at 26.6 s.
    Reproduce: .venv/bin/pytest -q tests/reliability/test_faults_camera_radio.py -k camera"""
    cfg = sitl_config(3, tinted=True)
    bridge_s = cfg.formation.track_bridge_s
    f = fly(camera_faults=[(FAULT_T0, 3, mode), (FAULT_T1, 3, None)], ui_at=(FAULT_T1 - 1.0,))
    step = 1.0 / cfg.formation.control_rate_hz

    # blimp 3 follows until the fault, then loses its track at most bridge_s after it
    assert invalid_s(f, 3, 0.0, FAULT_T0) == 0.0
    lost = next(s.t_s for s in f.samples if s.t_s >= FAULT_T0 and not s.valid[3])
    assert FAULT_T0 < lost <= FAULT_T0 + bridge_s + 2 * step, lost
    # ... and searches: SEARCHING, with the search setpoint, until the camera is back
    back = next(s.t_s for s in f.samples
                if s.t_s > lost and s.roles[3] == Role.FOLLOWER and s.valid[3])
    assert back > FAULT_T1, back                       # no frozen frame revived the track
    during = [s for s in f.samples if lost <= s.t_s < back]
    assert during and all(s.roles[3] == Role.SEARCHING and s.follows[3] == 1 for s in during)
    sps = [sp for t, sp in f.setpoints[3] if lost <= t < back]
    assert sps and all(searching_setpoint(sp, cfg) for sp in sps)
    # ... and re-acquires: following the leader with a valid track to the end
    assert all(s.roles[3] == Role.FOLLOWER and s.valid[3] and s.follows[3] == 1
               for s in f.samples if s.t_s >= back)

    # the operator is alerted: one alert, naming blimp 3, alert_after_s after the last frame
    camera_kinds = (AlertKind.CAMERA_LOST, AlertKind.CAMERA_FROZEN)
    alerts = [(t, k, s) for t, k, s in f.alerts if k in camera_kinds]
    assert [(k, s) for _, k, s in alerts] == [(kind, 3)]
    assert FAULT_T0 + alert_after_s - step < alerts[0][0] <= FAULT_T0 + alert_after_s + 2 * step
    assert [(k, s) for _, k, s in f.alerts] == [(kind, 3)]            # and no other alert
    ui = f.ui[FAULT_T1 - 1.0]
    shown = [a for a in ui["alerts"] if a["kind"] == kind.value and a["sysid"] == 3]
    assert len(shown) == 1 and "blimp 3" in shown[0]["text"]
    tile = next(b for b in ui["blimps"] if b["sysid"] == 3)
    assert tile["role"] == "searching"
    assert tile["camera"]["live"] is (mode == "freeze")   # a frozen camera still sends frames
    assert f.final_alerts == []                                        # cleared once it sees

    # the rest keep formation: blimp 2 keeps its track and follows its leader throughout
    assert invalid_s(f, 2) == invalid_s(baseline, 2) == 0.0
    assert all(s.roles[2] == Role.FOLLOWER and s.follows[2] == 1 for s in f.samples)


@pytest.mark.parametrize("mode", [c[0] for c in CAMERA_CASES])
def test_follower_camera_fault_leaves_the_other_follower_undisturbed(baseline, mode):
    """Nothing couples the followers but contact (and occlusion), so while blimp 3's camera is
    out, blimp 2 should fly as in the no-fault flight of the same seed: the same distance error,
    and no contact. Before the formation's slots, look-round and separation (formation.py),
    blimp 3's 10 s search brought it against blimp 2 (a touch at 17.99 s; blimp 2's distance
    error RMS 0.102 m against 0.093 m without the fault; other noise draws of its camera give
    0.072-0.096 m: the comparison tells flights apart): this was a strict xfail until then."""
    f = fly(camera_faults=[(FAULT_T0, 3, mode), (FAULT_T1, 3, None)])
    assert distance_rms(f, 2, SETTLE_S) == pytest.approx(distance_rms(baseline, 2, SETTLE_S),
                                                         abs=0.005)
    assert f.collisions == [] and baseline.collisions == []


# ---- 30 % radio loss and 300 ms latency -----------------------------------------------------

FORMATION_RMS_M = 0.25      # the formation bar of tests/groundstation/test_sitl_flight.py
SP_TIMEOUT_S = 1.0          # firmware/params.toml FS_SP_TIMEOUT
LATENCY_MARGIN_S = 0.05     # firmware tick (10 ms), lockstep tick (10 ms), jitter (3 ms), EMA
LOSS_MARGIN = 0.05          # about 3 sigma of a 0.3 loss ratio over ~1300 messages in frames


@pytest.fixture(scope="module")
def lossy() -> Flight:
    return fly(radio=LOSSY, ui_at=(FLIGHT_S - 1.0,))


def test_lossy_slow_radio_trips_no_failsafe_and_the_ground_station_shows_it(baseline, lossy):
    """Every radio frame lost with p = 0.30 and delayed by 300 ms (+ 0-3 ms), both ways (the
    wifi preset otherwise). Expected, from the firmware's timers: no failsafe at all.
    FS_SP_TIMEOUT (1 s) needs every one of 20 setpoints (20 Hz) lost in a row, p = 0.3^20 =
    3e-11 per second; FS_LINK_TIMEOUT (5 s) needs 5 s of silence with heartbeats, roles and
    setpoints all lost; the delay only shifts the stream. No setpoint is rejected: the firmware
    refuses setpoints for their content (NaN, limits, mode), never for their age. Every blimp
    arms (the arm is repeated each second). Telemetry still arrives, ~70 % of it. The ground
    station shows the degraded link: the loss ratio of its counters (LinkStats.rx_lost against
    rx_messages) reads 0.30 +- 0.05 and its latency estimate (half the COMMAND_LONG ->
    COMMAND_ACK round trip) 0.30-0.35 s, and the UI's state JSON carries both. The followers
    keep following: every lost track is found again within search_timeout_s (no LOST_LEADER),
    and each ends the flight following the leader with a valid track.
    Measured (seed 1, 40 s): no failsafe, 0 rejected; armed at 1.3-4.4 s (0.06 s without loss);
    loss ratio 0.28-0.32, latency 0.31-0.33 s (0.01 s without); BLIMP_STATE 537-567 vs
    794-797 received. The formation degrades (see the next test).
    Reproduce: .venv/bin/pytest -q tests/reliability/test_faults_camera_radio.py -k radio"""
    f = lossy
    assert f.failsafe_bits == {} and baseline.failsafe_bits == {}
    assert f.rejected == {1: 0, 2: 0, 3: 0}
    assert f.armed == {1: True, 2: True, 3: True}
    assert all(t <= ARM_REPEAT_S for t in f.armed_at.values()), f.armed_at
    for sysid, n in f.states.items():        # ~70 % of the telemetry still arrives
        assert n / baseline.states[sysid] == pytest.approx(1.0 - LOSSY.loss, abs=LOSS_MARGIN)

    # the ground station measures the link as it is ...
    for sysid, stats in f.link.items():
        ratio = stats.rx_lost / (stats.rx_messages + stats.rx_lost)
        assert ratio == pytest.approx(LOSSY.loss, abs=LOSS_MARGIN), (sysid, ratio)
        assert LOSSY.latency_s <= stats.latency_s <= LOSSY.latency_s + LATENCY_MARGIN_S, \
            (sysid, stats.latency_s)
        clean = baseline.link[sysid]
        assert clean.latency_s < 0.05 and clean.rx_lost / clean.rx_messages < 0.02
    # ... and the operator's page carries it
    for b in f.ui[FLIGHT_S - 1.0]["blimps"]:
        link = b["link"]
        assert link["alive"] and link["lost"] > 0 and link["quality"] is not None
        assert LOSSY.latency_s * 1e3 <= link["latency_ms"] <= (LOSSY.latency_s
                                                              + LATENCY_MARGIN_S) * 1e3
        assert link["predicted"]      # the loops steer past it (groundstation/delay.py)
    assert not any(b["link"]["predicted"] for b in baseline.ui["end"]["blimps"])

    # the followers search when they lose the leader, and find it again
    assert not any(k is AlertKind.LOST_LEADER for _, k, _ in f.alerts), f.alerts
    last = f.samples[-1]
    assert all(last.roles[k] == Role.FOLLOWER and last.valid[k] and last.follows[k] == 1
               for k in (2, 3))


def formation_holds(flight: Flight) -> None:
    for k in (2, 3):
        assert invalid_s(flight, k, SETTLE_S) == 0.0, (k, invalid_s(flight, k, SETTLE_S))
        assert distance_rms(flight, k, SETTLE_S) < FORMATION_RMS_M, \
            (k, distance_rms(flight, k, SETTLE_S))
    assert flight.collisions == []


def test_lossy_slow_radio_keeps_the_formation(lossy):
    """The formation as the no-fault flight keeps it: every follower keeps a valid track after
    SETTLE_S, its distance error RMS stays under the flight test's 0.25 m bar, no blimp touches
    another. It holds since the loops steer on the track predicted to when their setpoint
    lands (groundstation/delay.py; docs/groundstation.md "A lossy, slow radio"). Measured
    (seed 1): 0.11 / 0.16 m, no track lost, no contact (without the predictor 0.38 / 0.35 m,
    tracks lost 1.6 / 0.45 s). Not on every seed: over seeds 1-12 (24 followers) 0.24 m mean,
    0.17 median, 18 of 24 under the bar, 6 of the 12 flights meet all three bars (without it:
    0.60 m mean, none; before the ping's round trip was fixed, link.py: 0.27 m, 4 flights);
    the strict xfail below flies one that does not."""
    formation_holds(lossy)


def test_without_the_latency_predictor_the_lossy_slow_radio_breaks_the_formation(lossy):
    """The same flight with [gains] latency_compensation = false: the 300 ms in the loops
    (camera -> ground station -> radio -> firmware) cost them their phase margin. Measured
    (seed 1): 0.38 / 0.35 m, tracks lost 1.6 / 0.45 s. Bar: at least twice the error of the
    flight with the predictor, and a track lost."""
    cfg = sitl_config(3, tinted=True)
    off = fly(radio=LOSSY, cfg=dataclasses.replace(
        cfg, gains=dataclasses.replace(cfg.gains, latency_compensation=False)))
    for k in (2, 3):
        assert distance_rms(off, k, SETTLE_S) > 2.0 * distance_rms(lossy, k, SETTLE_S), k
    assert max(invalid_s(off, k, SETTLE_S) for k in (2, 3)) > 0.0


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "not on every seed: seed 3 flies 0.26 / 0.11 m (no track lost, no contact); over seeds "
    "1-12, 0.24 m mean and 6 of 12 flights meet the bars: 30 % loss and 300 ms together, "
    "never either alone (docs/groundstation.md 'A lossy, slow radio')"))
def test_lossy_slow_radio_keeps_the_formation_on_another_seed():
    """The bars of test_lossy_slow_radio_keeps_the_formation on seed 3: a strict xfail until
    they hold in general."""
    formation_holds(fly(radio=LOSSY, seed=3))


SLOW = dataclasses.replace(RADIO_PRESETS["wifi"], name="wifi-slow", latency_s=0.300)


def test_the_latency_predictor_foresees_the_followers_own_turn():
    """groundstation/delay.py against the simulated airframe: at each control step of a 300 ms
    flight (no loss), each follower's own yaw change from 0.1 s ago to when this step's
    setpoint lands (one measured latency on), as OwnMotion predicts it from the setpoints sent
    and the last gyro rate, against the World's truth. Measured (seed 1, 5-25 s): RMS error
    0.009 / 0.013 rad against 0.091 / 0.087 rad of turn (what a loop that ignores its own
    motion gets wrong); bar: under a third of it, and under 0.03 rad. (Before the tracker took
    the model's rate at each frame's time instead of the telemetry's, 300 ms old, the loops
    swung harder: 0.04-0.07 rad of error against 0.15-0.23 of turn.)"""
    cfg = sitl_config(3, tinted=True)
    pilot = ScriptedPilot(COURSE * 3, params=PilotParams(cruise=0.35))
    truth: dict[int, list] = {2: [], 3: []}
    asked = []
    with World(3, seed=SEED, scenario="vee", livery="tinted", radio=SLOW) as world:
        session = LockstepSession(world, cfg, pilot)
        pipeline = session.pipeline
        steps = 0
        while session.now_s < 25.0:
            session.tick()
            now = session.now_s
            for k in truth:
                truth[k].append((now, world.pose(k)["yaw_rad"]))
            if len(session.samples) > steps:
                steps = len(session.samples)
                if now >= SETTLE_S:
                    for k in truth:
                        lat = pipeline.latency_s[k]
                        got = pipeline.own_motion[k].motion(now - 0.1, now + lat, lat, lat)
                        asked.append((k, now - 0.1, now + lat, got.turned_rad))
    assert all(LOSSY.latency_s <= pipeline.latency_s[k] <= LOSSY.latency_s + LATENCY_MARGIN_S
               for k in truth)

    def yaw_at(k, t):          # the World's yaw at the first tick at or after t
        i = bisect.bisect_left(truth[k], (t - 1e-9,))
        return truth[k][i][1]

    for k in truth:
        errs, turns = [], []
        for kk, t0, t1, predicted in asked:
            if kk != k or t1 > truth[k][-1][0]:
                continue
            turn = math.remainder(yaw_at(k, t1) - yaw_at(k, t0), math.tau)
            errs.append(predicted - turn)
            turns.append(turn)
        assert len(errs) > 200
        assert rms(errs) < rms(turns) / 3.0 and rms(errs) < 0.03, (k, rms(errs), rms(turns))


def test_radio_loss_alone_keeps_the_formation(baseline):
    """30 % frame loss without the added latency (wifi's 4 ms): the firmware flies the last
    setpoint it got, 50 ms old on average, so the formation holds: valid tracks throughout,
    distance error RMS under 0.25 m, no contact. Measured (seed 1): RMS 0.14 / 0.12 m. (300 ms
    latency alone: 0.35 / 0.41 m, blimp 2's track lost 1.25 s: the latency does the damage.)"""
    f = fly(radio=dataclasses.replace(RADIO_PRESETS["wifi"], name="wifi-loss", loss=0.30))
    assert f.failsafe_bits == {} and f.rejected == {1: 0, 2: 0, 3: 0}
    for k in (2, 3):
        assert invalid_s(f, k, SETTLE_S) == 0.0
        assert distance_rms(f, k, SETTLE_S) < FORMATION_RMS_M
    assert f.collisions == []


def test_link_quality_reads_the_delivery_ratio(lossy):
    """LinkStats.quality (received / (received + lost) over the last QUALITY_WINDOW_S) reads
    ~0.70 on a link that delivers 70 % of the messages: within 0.10, about 3 sigma of a 0.3
    loss ratio over the ~150 radio frames of a 10 s window. Measured (seed 1): 0.64-0.76. (An
    average of 1 / (1 + gap) per received message over-read this link at 0.83-0.92.)"""
    for sysid, stats in lossy.link.items():
        assert stats.quality == pytest.approx(1.0 - LOSSY.loss, abs=2 * LOSS_MARGIN), \
            (sysid, stats.quality)


def test_no_fault_flight_keeps_the_formation(baseline):
    """The reference every faulted flight is compared with: both followers keep a valid track
    throughout, distance error RMS under 0.25 m, no alert, no failsafe, no contact. Measured
    (seed 1): RMS 0.09 / 0.08 m."""
    for k in (2, 3):
        assert invalid_s(baseline, k) == 0.0
        assert distance_rms(baseline, k, SETTLE_S) < FORMATION_RMS_M
    assert baseline.alerts == [] and baseline.failsafe_bits == {} and baseline.collisions == []
