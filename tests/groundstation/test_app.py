"""The ground station as a whole (issue 5): the Pipeline (the same classes lockstep SITL uses)
turns frames into follower setpoints and operator sticks into the leader's; the asyncio
GroundStation never stops on a bad frame, a dead camera or garbage MAVLink; each session's
.tlog is read by pymavlink's mavlogdump.py and frames.jsonl holds the frame times and detections;
`blimp-gs fly` and `blimp-gs calibrate` run from the command line."""

from __future__ import annotations

import asyncio
import importlib.util
import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import mavlink_dialect
from groundstation import formation
from groundstation.app import CameraReader, GroundStation, Pipeline, Telemetry
from groundstation.cli import main
from groundstation.config import Formation, sitl_config
from groundstation.control import SetpointMode
from groundstation.layout import BlimpEstimate, LayoutEstimate
from groundstation.pilot import ManualInput, OperatorCommand, OperatorOutput
from groundstation.swarm import AlertKind, Role
from tests.groundstation.frames import blank, draw_blimp, hue_bgr, jpeg

VENV_BIN = Path(sys.executable).parent


def leader_frame(cfg, distance=1.6, bearing=0.1, yaw=math.pi / 2, seed=0):
    """A frame showing blimp 1 (the leader) at (distance, bearing)."""
    img = blank(noise_sigma=3.0, seed=seed)
    lo, hi = cfg.blimp(1).identity.hue_range
    hue = ((lo + ((hi - lo) % 180) // 2) % 180)
    draw_blimp(img, distance * math.sin(bearing), 0.0, distance * math.cos(bearing), yaw,
               hue_bgr(hue))
    return img


def test_pipeline_followers_follow_what_their_cameras_see():
    cfg = sitl_config(3, formation=Formation(slot_bearing_rad=0.0))  # the paper: psi_set = 0
    pipe = Pipeline(cfg)
    sticks = OperatorOutput(OperatorCommand(forward=0.5, vertical=0.0, yaw=-0.2))
    setpoints = {}
    for k in range(30):
        t = k / 30
        pipe.on_frame(2, t, leader_frame(cfg, 1.9, 0.2, seed=k))   # 2 sees 1, far, right
        pipe.on_frame(3, t, blank(seed=k))                         # 3 sees nothing
        setpoints = pipe.step(t, sticks)
    assert pipe.swarm.role(2) is Role.FOLLOWER and pipe.swarm.role(3) is Role.SEARCHING
    lead, f2, f3 = setpoints[1], setpoints[2], setpoints[3]
    assert lead.mode is SetpointMode.OPERATOR
    assert lead.force_x_n == pytest.approx(0.5 * pipe.scale.force_x_max_n)
    assert lead.torque_z_nm == pytest.approx(-0.2 * pipe.scale.torque_z_max_nm)
    # blimp 2: too far (1.9 > 1.5) and to the right: forward and nose right
    assert f2.mode is SetpointMode.FOLLOWER and f2.force_x_n > 0 and f2.torque_z_nm > 0
    assert pipe.estimate(2, 1, 1.0).distance_m == pytest.approx(1.9, rel=0.05)
    # blimp 3: searching, rotating in place
    assert f3.force_x_n == 0.0 and f3.torque_z_nm != 0.0


def tel(t, height_m):
    return Telemetry(t, height_m, 0.0, 0.0, 0.0, 0.0, 0.0, True, 3, 0)


SEARCH_HEIGHT_CASES = [
    # (what, the target's telemetry height or None, the height the search must hold)
    ("level_with_the_target", 1.45, 1.45),
    ("no_target_telemetry_holds_where_it_began", None, 1.30),
]


@pytest.mark.parametrize("what,target_h,held", SEARCH_HEIGHT_CASES,
                         ids=[c[0] for c in SEARCH_HEIGHT_CASES])
def test_a_searching_blimp_holds_a_fixed_height_while_it_sinks(what, target_h, held):
    # blimp 3 sees nothing and searches; its altimeter says it sinks 2 cm per step: the height
    # setpoint must not follow it down (a target re-read each step held nothing)
    cfg = sitl_config(3)
    pipe = Pipeline(cfg)
    heights = []
    for k in range(40):
        t = k / 20
        pipe.on_telemetry(3, tel(t, 1.30 - 0.02 * k))
        if target_h is not None:
            pipe.on_telemetry(1, tel(t, target_h))
        pipe.on_frame(3, t, blank(seed=k))
        heights.append(pipe.step(t)[3].height_m)
    assert pipe.swarm.role(3) is Role.SEARCHING
    assert heights == pytest.approx([held] * len(heights))


SLOT_CASES = [
    # (what, slot [rad], who follows blimp 1, expected psi_setpoint per follower)
    ("two_followers_side_by_side", 0.25, (2, 3), {2: 0.25, 3: -0.25}),
    ("one_follower_keeps_the_paper", 0.25, (2,), {2: 0.0}),
    ("slots_off", 0.0, (2, 3), {2: 0.0, 3: 0.0}),
]


@pytest.mark.parametrize("what,slot,followers,expected", SLOT_CASES,
                         ids=[c[0] for c in SLOT_CASES])
def test_followers_get_bearing_slots(what, slot, followers, expected):
    cfg = sitl_config(3, formation=Formation(slot_bearing_rad=slot))
    pipe = Pipeline(cfg)
    for s in (2, 3):
        pipe.swarm.s.follows[s] = 1 if s in followers else 2
    assert {s: pipe.slot_bearing(s, 1) for s in followers} == pytest.approx(expected)


@pytest.mark.parametrize("keep,third", [
    # the default: blimp 3 holds a track of the old leader and keeps following it
    (True, (Role.FOLLOWER, 1)),
    # the paper's: it searches for the new leader
    (False, (Role.SEARCHING, 2)),
])
def test_pipeline_switch_with_mutual_visibility(keep, third):
    pipe = switched(keep)
    assert pipe.swarm.leader == 2
    assert (pipe.swarm.role(1), pipe.swarm.follows(1)) == (Role.FOLLOWER, 2)
    assert (pipe.swarm.role(3), pipe.swarm.follows(3)) == third


def switched(keep: bool, frames: int = 10, formation: Formation | None = None) -> Pipeline:
    """Blimp 1 leads, 2 and 3 follow it; a switch to 2 is asked at the 6th frame, with 1 and
    2 seeing each other and 3 seeing only 1."""
    cfg = sitl_config(3, formation=formation or Formation(handover_keep_tracks=keep))
    pipe = Pipeline(cfg)
    for k in range(frames):
        t = k / 30
        img_of_2 = blank(seed=k)
        lo, hi = cfg.blimp(2).identity.hue_range
        draw_blimp(img_of_2, 0.2, 0.0, 1.5, math.pi / 2, hue_bgr((lo + hi) // 2))
        pipe.on_frame(1, t, img_of_2)                      # the leader sees blimp 2
        pipe.on_frame(2, t, leader_frame(cfg, seed=k))     # blimp 2 sees the leader
        pipe.on_frame(3, t, leader_frame(cfg, seed=k))     # blimp 3 sees only the leader
        pipe.step(t, OperatorOutput(OperatorCommand(), leader_request=2 if k == 5 else 0))
    return pipe


@pytest.mark.parametrize("pre_turn", [0.3, 0.0])
def test_a_blimp_kept_on_the_old_leader_turns_toward_the_new_one(pre_turn):
    # after the switch blimp 3 follows blimp 1 (seen dead ahead); the layout places the new
    # leader 2 on its right: it holds 1 on the left of its frame, turned toward 2 (0: off)
    pipe = switched(True, formation=Formation(regroup_pre_turn_rad=pre_turn))
    assert (pipe.swarm.follows(3), pipe.swarm.regroups(3)) == (1, True)
    places = {2: placed(2, 0.0, 0.0), 1: placed(1, 0.0, -2.0, math.pi / 2),
              3: placed(3, -2.0, -1.2)}          # 1 ahead of 3, 2 ahead and to its right
    pipe.layout_at = lambda t_s, leader=None: LayoutEstimate(t_s, 2, places)
    t = 10 / 30
    pipe.on_frame(3, t, leader_frame(pipe.cfg, seed=10))
    pipe.step(t)
    assert pipe.status[3].slot_mode == ("pre-turn" if pre_turn else "slot")
    if pre_turn:
        # the leader placed at its right: whom it follows held on the left of its frame
        line = formation.sight_line(places[3], places[2], pipe.ahead[3])
        assert line[1] > Formation().regroup_pre_turn_from_rad
        assert pipe.status[3].setpoint.torque_z_nm > 0       # nose right, toward 2


def placed(sysid, x, y, heading=0.0, observable=True):
    return BlimpEstimate(sysid, x, y, heading, 1.2, np.eye(3) * 0.01, 0.01, True, observable,
                         0.1, 0.1)


REGROUP_CASES = [
    # (what, blimp 3's place and heading in the leader's frame, its camera may turn to it)
    ("behind_facing_it", (-2.2, 0.3, 0.0), True),
    ("beside_it", (-0.6, -1.8, 0.0), True),      # the leader on its right: an 83 deg turn
    ("facing_away", (-2.2, 0.3, math.pi), False),                     # a 180 deg turn
    ("too_near", (-1.2, 0.0, 0.0), False),      # 0.8 m ahead of its camera: not seen whole
    ("too_far", (-3.5, 0.0, 0.0), False),
    ("not_observable", (-2.2, 0.3, 0.0, False), False),
]


@pytest.mark.parametrize("what,place,regroups", REGROUP_CASES,
                         ids=[c[0] for c in REGROUP_CASES])
def test_a_follower_of_a_follower_regroups_where_the_layout_places_the_leader(
        what, place, regroups):
    # after a switch blimp 3 follows blimp 1, which follows the new leader 2; without a
    # camera track of 2, the layout alone says whether a short turn brings 2 into view
    for turn_max, expect in ((1.6, regroups), (0.0, False)):       # 0: off
        cfg = sitl_config(3, formation=Formation(regroup_turn_max_rad=turn_max))
        pipe = Pipeline(cfg)
        pipe._layout_now = LayoutEstimate(0.0, 2, {2: placed(2, 0.0, 0.0),
                                                  1: placed(1, -1.9, -0.5),
                                                  3: placed(3, *place)})
        assert pipe.can_join(3, 2, 0.0) is expect, (what, turn_max)


BAD_INPUTS = [
    # (what, frame, counted as a bad frame)
    ("none", None, 0),                 # the camera gave no frame: not a bad one
    ("wrong_shape", np.zeros((10,), np.uint8), 1),
    ("float_image", np.random.default_rng(0).random((240, 320, 3)), 0),
    ("garbage_bytes_object", b"\xff\xd8 not a frame", 1),
]


@pytest.mark.parametrize("what,frame,bad", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_a_bad_frame_never_raises(what, frame, bad):
    cfg = sitl_config(2)
    gs = GroundStation(cfg, links={}, cameras={})
    gs.process_frame(1, 1, frame, 0.0)
    gs.tick(0.1)
    # handled as input, not swallowed as a bug: no error counted, the frame processed
    assert gs.stats.errors == 0 and gs.stats.bad_frames == bad and gs.stats.frames == 1
    assert gs.stats.control_steps == 1


class Endpoint:
    """A UDP 'blimp' that sends garbage and telemetry to whoever writes to it."""

    def __init__(self, dialect, sysid):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.d, self.sysid = dialect, sysid
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.rx = dialect.MAVLink(None)
        self.kinds: list[str] = []
        self.peer = None

    def pump(self):
        while True:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except BlockingIOError:
                break
            self.kinds += [m.get_type() for m in self.rx.parse_buffer(data) or []]
        if self.peer is not None:
            self.sock.sendto(bytes(np.random.default_rng(len(self.kinds)).integers(
                0, 256, 200, np.uint8)), self.peer)
            msg = self.d.MAVLink_blimp_state_message(
                1, 0, 0, 0, 0, 0, 0.0, 1.1, 0, 0, [0, 0, 0, 0], 0, 0, 0, 0, 2, 1, 3, 100)
            self.sock.sendto(msg.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256
            # the connect-time check (docs/dialect.md): a blimp of our dialect, else not flown
            ver = self.d.MAVLink_autopilot_version_message(
                0, 0x00010000, 0, 0, 0, list(mavlink_dialect.dialect_checksum()), [0] * 8,
                [0] * 8, 0, 0, 0)
            self.sock.sendto(ver.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256


def test_dead_cameras_and_garbage_mavlink_never_stop_the_loop(dialect, tmp_path):
    cfg = sitl_config(2)
    ends = {k: Endpoint(dialect, k) for k in (1, 2)}
    cfg = cfg.__class__(**{**cfg.__dict__, "blimps": tuple(
        b.__class__(**{**b.__dict__, "mavlink_url": f"udpout:127.0.0.1:{ends[b.sysid].port}",
                       "camera": "http://127.0.0.1:9/dead.mjpg"}) for b in cfg.blimps)})
    gs = GroundStation(cfg, operator=ManualInput(), log_dir=tmp_path)

    async def fly():
        task = asyncio.create_task(gs.run(2.0))
        while not task.done():
            for e in ends.values():
                e.pump()
            await asyncio.sleep(0.01)
        return await task

    stats = asyncio.run(fly())
    assert stats.control_steps >= 20 and stats.errors == 0
    for e in ends.values():
        assert {"HEARTBEAT", "BLIMP_SETPOINT", "BLIMP_SWARM_ROLE"} <= set(e.kinds)
        e.sock.close()
    # telemetry got through the garbage
    assert gs.pipeline.status[2].telemetry is not None
    assert gs.links[2].stats.bad_packets > 0
    # no camera: the follower searches (rotates), it does not crash or wait; the UI is told
    assert gs.pipeline.swarm.role(2) is Role.SEARCHING
    kinds = {(a.kind, a.sysid) for a in gs.pipeline.alerts(gs.now())}
    assert {(AlertKind.CAMERA_LOST, 1), (AlertKind.CAMERA_LOST, 2)} <= kinds
    assert not any(k is AlertKind.LINK_LOST for k, _ in kinds)  # telemetry does arrive
    # the session's tlog is a standard one
    dump = subprocess.run([sys.executable, str(VENV_BIN / "mavlogdump.py"), "--types",
                           "HEARTBEAT", str(tmp_path / "session.tlog")],
                          capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("HEARTBEAT") >= 2


def test_camera_from_a_file_and_frames_log(tmp_path):
    cfg = sitl_config(2)
    video = tmp_path / "cam.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    for k in range(20):
        writer.write(leader_frame(cfg, seed=k))
    writer.release()
    cams = {1: CameraReader(str(tmp_path / "missing.avi")), 2: CameraReader(str(video))}
    gs = GroundStation(cfg, links={}, cameras=cams, log_dir=tmp_path / "log")
    asyncio.run(gs.run(1.5))
    lines = [json.loads(x) for x in (tmp_path / "log" / "frames.jsonl").read_text().splitlines()]
    seen = [d for line in lines if line["observer"] == 2 for d in line["detections"]]
    assert seen and all(d["sysid"] == 1 for d in seen)
    assert all(line["t_s"] >= line["captured_s"] - 1e-6 for line in lines)


def test_cli_calibrate_on_a_recorded_video(tmp_path, capsys):
    cfg = sitl_config(2)
    video = tmp_path / "calib.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    for k in range(10):
        writer.write(cv2.imdecode(np.frombuffer(jpeg(leader_frame(cfg, 1.5, 0.0, seed=k)),
                                                np.uint8), cv2.IMREAD_COLOR))
    writer.release()
    lo, hi = cfg.blimp(1).identity.hue_range
    rc = main(["calibrate", "--camera", str(video), "--distance", "1.5", "--hue", f"{lo},{hi}",
               "--frames", "8", "--timeout", "10"])
    out = capsys.readouterr().out
    assert rc == 0, out
    focal = float(out.split("; f = ")[1].split()[0])
    assert focal == pytest.approx(cfg.blimp(1).calibration.focal_px, rel=0.03)


def test_cli_fly_sitl_with_nothing_listening(tmp_path, capsys):
    rc = main(["fly", "--sitl", "2", "--duration", "1.0", "--log-dir", str(tmp_path)])
    assert rc == 0
    assert "control steps" in capsys.readouterr().out
    assert list(tmp_path.glob("*/session.tlog"))


def test_cli_bad_swarm_file_names_the_line(tmp_path, capsys):
    bad = tmp_path / "swarm.toml"
    bad.write_text("[[blimp]]\nsysid = 300\n")
    assert main(["fly", "--swarm", str(bad)]) == 2
    assert f"{bad}:2: blimp[0].sysid" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("groundstation.ui") is None,
                    reason="groundstation.ui (the operator UI issue) is missing")
def test_cli_fly_with_the_ui(tmp_path, capsys):
    rc = main(["fly", "--sitl", "1", "--duration", "2.0", "--ui", "--ui-port", "0",
               "--log-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "operator UI at http://127.0.0.1:" in out


def test_arm_at_start_waits_for_the_dialect_check_and_stops_once_armed():
    # `blimp-gs fly --arm`: blimp 1 answers its version request late (a lossy link) and is
    # still armed after it; the repeats stop once it reports armed, or after ARM_WINDOW_S
    from groundstation.app import ARM_WINDOW_S

    cfg = sitl_config(2)
    gs = GroundStation(cfg, links={}, cameras={}, arm=True)
    assert not gs.auto_arm_due(1, 0.0) and not gs.auto_arm_due(1, 8.0)  # not checked yet
    gs.compat[1] = gs.compat[2] = None                                  # checked at 9 s
    assert gs.auto_arm_due(1, 9.0) and gs.auto_arm_due(2, 9.0)
    gs.pipeline.on_telemetry(1, Telemetry(10.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, 3, 0))
    gs.pipeline.on_telemetry(2, Telemetry(10.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 3, 0))
    assert not gs.auto_arm_due(1, 10.0)                                 # armed: done
    assert gs.auto_arm_due(2, 9.0 + ARM_WINDOW_S)                        # still trying ...
    assert not gs.auto_arm_due(2, 9.1 + ARM_WINDOW_S)                    # ... for the window
    gs2 = GroundStation(cfg, links={}, cameras={}, arm=True)
    gs2.compat[1] = None
    gs2.arm_until_s = -math.inf                                         # the operator disarmed
    assert not gs2.auto_arm_due(1, 1.0)
    assert not GroundStation(cfg, links={}, cameras={}).auto_arm_due(1, 1.0)  # no --arm


def test_the_pipeline_times_a_search_from_its_start():
    # blimp 3 sees nothing from the start: it turns for search_backoff_after_s, then backs away;
    # blimp 2 searches, finds the leader at 2 s, loses it at 6 s: its search clock restarts
    cfg = sitl_config(3, formation=Formation(slot_bearing_rad=0.0, search_backoff_after_s=12.0))
    pipe = Pipeline(cfg)
    back = {2: [], 3: []}
    for k in range(int(20.0 * 20)):
        t = k / 20
        seen = 2.0 <= t < 6.0
        pipe.on_frame(2, t, leader_frame(cfg, 1.5, 0.0, seed=k) if seen else blank(seed=k))
        pipe.on_frame(3, t, blank(seed=k))
        sps = pipe.step(t)
        for s in (2, 3):
            if (pipe.swarm.role(s) is Role.SEARCHING and sps[s].force_x_n < 0.0
                    and sps[s].torque_z_nm == 0.0):
                back[s].append(t)
    after = cfg.formation.search_backoff_after_s
    assert back[3] and back[3][0] == pytest.approx(after, abs=0.06)
    # blimp 2's track outlives its last frame by track_bridge_s: its search starts then
    start_2 = 6.0 + cfg.formation.track_bridge_s
    assert back[2] and back[2][0] == pytest.approx(start_2 + after, abs=0.15)


class SteppedCamera:
    """A camera whose newest frame the test sets."""

    def __init__(self):
        self.got = None

    def latest(self):
        return self.got


def test_detection_workers_give_the_tracks_that_inline_detection_gives(tmp_path):
    """`detect_workers`: each camera's detector runs in a worker thread, one frame in detection
    per camera, and the loop takes the result into the tracks on a later tick. Fed the same
    frames at the same capture times, the tracks and the logged detections equal those of
    detection inside the loop (detect_workers 0)."""
    import time

    cfg = sitl_config(2)
    frames = [leader_frame(cfg, 1.4 + 0.05 * k, 0.1 - 0.02 * k, seed=k) for k in range(8)]
    runs = {}
    for workers in (0, 2):
        cam = SteppedCamera()
        gs = GroundStation(cfg, links={}, cameras={2: cam}, detect_workers=workers,
                           log_dir=tmp_path / f"w{workers}", console=False)
        for k, frame in enumerate(frames):
            cam.got = (k + 1, gs.t0 + 0.1 * k, frame)
            gs.tick(0.1 * k)
            # with workers the tick only hands the frame over: it is taken in on a later tick
            assert gs.stats.frames == (k + 1 if workers == 0 else k)
            while gs._detecting and gs._detecting.get(2):        # the worker's frame is done
                time.sleep(0.001)
                if gs._detecting[2][0].done():
                    gs.tick(0.1 * k + 0.01)
        est = gs.pipeline.estimate(2, 1, 0.8)
        gs.shutdown()
        lines = (tmp_path / f"w{workers}" / "frames.jsonl").read_text().splitlines()
        runs[workers] = (est.distance_m, est.bearing_rad, [json.loads(x)["detections"]
                                                          for x in lines])
    assert runs[0][2] and all(runs[0][2])                          # it saw the leader
    assert runs[2] == runs[0]


def test_the_operators_arm_is_sent_again_until_the_blimp_reports_armed():
    """An arm from the UI goes out at once and, while the blimp does not report armed, again
    at each heartbeat for ARM_WINDOW_S (a Wi-Fi link drops a datagram now and then, and one
    lost COMMAND_LONG left a blimp disarmed); armed telemetry, a disarm or the emergency stop
    end the repeats."""
    from groundstation.app import ARM_WINDOW_S

    cfg = sitl_config(2)
    gs = GroundStation(cfg, links={}, cameras={})
    gs._operator_actions(OperatorOutput(OperatorCommand(), arm=((0, True, False),)), 10.0)
    assert gs.asked_arm_due(1, 11.0) and gs.asked_arm_due(2, 11.0)
    gs.pipeline.on_telemetry(1, Telemetry(11.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, 3, 0))
    assert not gs.asked_arm_due(1, 12.0)                          # armed: done
    assert gs.asked_arm_due(2, 10.0 + ARM_WINDOW_S)
    assert not gs.asked_arm_due(2, 10.1 + ARM_WINDOW_S)           # the window is over
    gs._operator_actions(OperatorOutput(OperatorCommand(), arm=((2, True, False),)), 20.0)
    gs._operator_actions(OperatorOutput(OperatorCommand(), arm=((2, False, False),)), 20.5)
    assert not gs.asked_arm_due(2, 21.0)                          # disarmed: no re-arm
    gs._operator_actions(OperatorOutput(OperatorCommand(), arm=((0, True, False),)), 30.0)
    gs._operator_actions(OperatorOutput(OperatorCommand(), estop=True), 30.2)
    assert not gs.asked_arm_due(1, 31.0) and not gs.asked_arm_due(2, 31.0)
