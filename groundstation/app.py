"""The ground station (DESIGN.md "groundstation/"): `Pipeline` is the I/O-free work (frames ->
detections -> tracks, eqs 1-3; roles and the leader switch; follower PIDs, eqs 5-8; operator ->
leader), also used in-process by lockstep simulation (contract 4: same classes). `GroundStation`
runs it in one asyncio loop with a MAVLink link and a camera thread per blimp, never blocking on
a dead one, and logs a standard .tlog plus frames.jsonl (frame times, detections) per session.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import mavlink_dialect
from groundstation.config import SwarmConfig
from groundstation.control import (
    FollowerInputs,
    FollowerState,
    Setpoint,
    follower_step,
    hold_setpoint,
    search_setpoint,
)
from groundstation.estimate import Tracker, TrackEstimate, TrackParams
from groundstation.pilot import (
    ManualInput,
    OperatorCommand,
    OperatorOutput,
    OperatorSource,
    OperatorView,
    Pose,
    StickScale,
    operator_setpoint,
)
from groundstation.swarm import Alert, AlertKind, Role, Swarm, SwitchAssistant
from groundstation.vision import BlimpDetector, Detection, targets_for

TELEMETRY_STALE_S = 1.0
CAMERA_LOST_S = 2.0
CAMERA_FROZEN_S = 1.0     # byte-identical frames for longer than this: a frozen camera
FROZEN_SAMPLE_STRIDE = 8  # frames are compared on every 8th row and column (1/64 of the pixels)
LINK_LOST_S = 3.0
REBOOT_BACKSTEP_MS = 500  # BLIMP_STATE.time_boot_ms going back by more: the blimp restarted
ARM_WINDOW_S = 5.0        # `--arm`: arm commands for this long after a blimp's dialect check
REARM_TRY_S = 0.5         # after a reboot in flight: an arm command this often ...
REARM_TIMEOUT_S = 10.0    # ... for at most this long
MAV_CMD_COMPONENT_ARM_DISARM = 400


@dataclass(frozen=True)
class Telemetry:
    """What the ground station keeps of a blimp's BLIMP_STATE."""
    t_s: float
    height_m: float
    climb_rate_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float
    armed: bool
    mode: int
    failsafe: int
    rotor: tuple[float, ...] = ()
    time_boot_ms: int = -1              # [ms] since the firmware started; -1: unknown


def telemetry_from_state(msg: Any, t_s: float) -> Telemetry:
    """A BLIMP_STATE message -> Telemetry (fields as in blimp.xml)."""
    return Telemetry(t_s, float(msg.height_m), float(msg.climb_rate_m_s), float(msg.roll_rad),
                     float(msg.pitch_rad), float(msg.yaw_rad), float(msg.yaw_rate_rad_s),
                     bool(msg.armed), int(msg.mode), int(msg.failsafe), tuple(msg.rotor),
                     int(msg.time_boot_ms))


@dataclass
class BlimpStatus:
    """Everything the pipeline knows about one blimp (for control, logs and the UI)."""
    sysid: int
    telemetry: Telemetry | None = None
    follower: FollowerState = field(default_factory=FollowerState)
    following: int = 0                  # whose track the follower PIDs were last run on
    last_step_s: float | None = None
    last_bearing: dict[int, float] = field(default_factory=dict)
    last_detections: list[Detection] = field(default_factory=list)
    frames: int = 0
    bad_frames: int = 0
    last_frame_s: float | None = None
    setpoint: Setpoint | None = None
    frame_sample: bytes | None = None   # sparse pixel sample of the last frame (frozen check)
    frozen_since_s: float | None = None  # time of the image the frames keep repeating
    search_height_m: float | None = None  # height held since the search began [m]
    search_since_s: float | None = None   # when the search began
    frozen_frames: int = 0


class Pipeline:
    """One swarm's ground-station logic, stepped with time passed in."""

    def __init__(self, cfg: SwarmConfig, track_params: TrackParams | None = None,
                 stick_scale: StickScale | None = None):
        self.cfg = cfg
        f = cfg.formation
        params = track_params or TrackParams(bridge_s=f.track_bridge_s)
        self.detectors = {b.sysid: BlimpDetector(targets_for(b.sysid, cfg.blimps))
                          for b in cfg.blimps}
        self.trackers = {b.sysid: Tracker(b.sysid, b.calibration,
                                          [o.sysid for o in cfg.blimps if o.sysid != b.sysid],
                                          params)
                         for b in cfg.blimps}
        self.swarm = Swarm(cfg.order, cfg.initial_leader, f.search_timeout_s)
        self.assistant = SwitchAssistant(f.assistant_turn_rate_rad_s, hold_s=f.assistant_hold_s)
        self.status = {b.sysid: BlimpStatus(b.sysid) for b in cfg.blimps}
        self.incompatible: dict[int, str] = {}   # sysid -> what to flash (docs/dialect.md)
        self.link_problems: dict[int, str] = {}  # sysid -> why its link is down (Link.last_error)
        self.reboots: dict[int, int] = {}        # sysid -> restarts seen in this session
        self.scale = stick_scale or StickScale(force_x_max_n=cfg.gains.force_x_max_n)
        self.last_command = OperatorCommand()
        self.now_s = 0.0

    # -- inputs ------------------------------------------------------------------------------

    def on_frame(self, observer: int, t_s: float, frame_bgr: np.ndarray | None) -> list[Detection]:
        """Detect every other blimp in observer's frame and update its tracks. A bad frame is
        counted and treated as a frame that shows nothing; so is a repeated one (byte-identical
        to the frame before it on a sparse sample: a live sensor's noise never repeats, so it
        carries no new measurement and must not keep a track alive). None: the camera gave no
        frame (the tracks age; no frame for CAMERA_LOST_S is an alert)."""
        st = self.status[observer]
        dets: list[Detection] = []
        if frame_bgr is not None and not self._repeated(st, t_s, frame_bgr):
            try:
                dets = self.detectors[observer].detect(frame_bgr)
            except cv2.error:
                st.bad_frames += 1
        tel = st.telemetry
        yaw_rate = tel.yaw_rate_rad_s if tel is not None and t_s - tel.t_s < TELEMETRY_STALE_S \
            else 0.0
        self.trackers[observer].update(t_s, dets, yaw_rate)
        if frame_bgr is not None:
            st.frames += 1
            st.last_frame_s = t_s
        st.last_detections = dets
        return dets

    @staticmethod
    def _repeated(st: BlimpStatus, t_s: float, frame: np.ndarray) -> bool:
        """True when frame repeats the previous one (compared on every FROZEN_SAMPLE_STRIDE-th
        row and column); keeps the start of the repetition in st.frozen_since_s."""
        k = FROZEN_SAMPLE_STRIDE
        sample = frame[::k, ::k].tobytes() if getattr(frame, "ndim", 0) >= 2 else None
        if sample is not None and sample == st.frame_sample:
            if st.frozen_since_s is None:
                st.frozen_since_s = st.last_frame_s if st.last_frame_s is not None else t_s
            st.frozen_frames += 1
            return True
        st.frame_sample = sample
        st.frozen_since_s = None
        return False

    def on_telemetry(self, sysid: int, tel: Telemetry) -> bool:
        """Keep a blimp's telemetry. Returns True when it shows a restart (time since boot
        went back by more than REBOOT_BACKSTEP_MS): the blimp rejoins the swarm as a follower
        (Swarm.rejoin; the lead passes on if it led) with fresh follower loops."""
        if sysid not in self.status:
            return False
        st = self.status[sysid]
        prev, st.telemetry = st.telemetry, tel
        if (prev is None or prev.time_boot_ms < 0 or tel.time_boot_ms < 0
                or tel.time_boot_ms + REBOOT_BACKSTEP_MS >= prev.time_boot_ms):
            return False
        self.reboots[sysid] = self.reboots.get(sysid, 0) + 1
        st.follower, st.following, st.last_step_s = FollowerState(), 0, None
        self.swarm.rejoin(sysid, tel.t_s, lambda o, g: self.has_track(o, g, tel.t_s))
        return True

    def fresh_telemetry(self, sysid: int, t_s: float) -> Telemetry | None:
        tel = self.status[sysid].telemetry
        return tel if tel is not None and t_s - tel.t_s <= TELEMETRY_STALE_S else None

    # -- visibility --------------------------------------------------------------------------

    def estimate(self, observer: int, target: int, t_s: float) -> TrackEstimate | None:
        if observer == target or observer not in self.trackers:
            return None
        return self.trackers[observer].estimate(target, t_s)

    def sees(self, observer: int, target: int, t_s: float) -> bool:
        est = self.estimate(observer, target, t_s)
        return est is not None and est.seen

    def has_track(self, observer: int, target: int, t_s: float) -> bool:
        est = self.estimate(observer, target, t_s)
        return est is not None and est.valid

    # -- the control step --------------------------------------------------------------------

    def step(self, t_s: float, operator: OperatorOutput | None = None) -> dict[int, Setpoint]:
        """Roles, the switch and one setpoint per blimp at time t_s."""
        self.now_s = t_s
        out = operator or OperatorOutput(OperatorCommand())
        if out.accept_proposal:
            proposal = self.assistant.accept(t_s)
            if proposal is not None:
                self.swarm.request_switch(proposal.new_leader, t_s, "assistant")
        if out.leader_request:
            self.swarm.request_switch(out.leader_request, t_s, "operator")
        self.swarm.tick(t_s, lambda o, g: self.sees(o, g, t_s),
                        lambda o, g: self.has_track(o, g, t_s))
        leader = self.swarm.leader
        tel = self.fresh_telemetry(leader, t_s)
        self.assistant.update(t_s, self.cfg.order, leader, out.command.yaw,
                              tel.yaw_rate_rad_s if tel else None)
        self.last_command = out.command
        setpoints = {}
        for sysid in self.cfg.order:
            try:
                sp = self._setpoint(sysid, t_s, out.command)
            except (ValueError, ArithmeticError):
                sp = hold_setpoint(sysid)
            self.status[sysid].setpoint = sp
            setpoints[sysid] = sp
        return setpoints

    def _setpoint(self, sysid: int, t_s: float, command: OperatorCommand) -> Setpoint:
        st = self.status[sysid]
        role = self.swarm.role(sysid)
        dt = 0.0 if st.last_step_s is None else t_s - st.last_step_s
        st.last_step_s = t_s
        tel = self.fresh_telemetry(sysid, t_s)
        if role is Role.LEADER:
            st.following, st.search_height_m, st.search_since_s = 0, None, None
            return operator_setpoint(command, sysid, self.scale)
        target = self.swarm.follows(sysid)
        est = self.estimate(sysid, target, t_s)
        if est is not None and est.valid:
            st.last_bearing[target] = est.bearing_rad
        if role is Role.FOLLOWER and est is not None and est.valid:
            if st.following != target:
                st.follower, st.following, dt = FollowerState(), target, 0.0  # fresh loops
            leader_tel = self.fresh_telemetry(target, t_s)
            inputs = FollowerInputs(est, tel.height_m if tel else None,
                                    tel.pitch_rad if tel else 0.0,
                                    leader_tel.height_m if leader_tel else None)
            st.follower, sp = follower_step(st.follower, self.cfg.gains, self.cfg.formation,
                                            sysid, inputs, dt, self.slot_bearing(sysid, target))
            st.search_height_m = st.search_since_s = None
            return sp
        st.following = 0
        # Search level with whom it follows (its telemetry), else at the height where the search
        # began: a height target re-read from the altimeter every step holds nothing, and a
        # searching blimp sank to the floor that way.
        if st.search_height_m is None and tel is not None:
            st.search_height_m = tel.height_m
        if st.search_since_s is None:
            st.search_since_s = t_s
        target_tel = self.fresh_telemetry(target, t_s) if target in self.status else None
        height = target_tel.height_m if target_tel is not None else st.search_height_m
        return search_setpoint(sysid, self.cfg.gains, self.cfg.formation, height,
                               st.last_bearing.get(target, 1.0), t_s - st.search_since_s)

    def slot_bearing(self, sysid: int, target: int) -> float:
        """psi_setpoint of eq (8) for this follower: 0 (the paper) when it is the only one of
        its leader, else its slot +s, -s, +2s, ... by its rank in the swarm order."""
        f = self.cfg.formation
        mates = [s for s in self.cfg.order if s != target and self.swarm.follows(s) == target]
        if len(mates) < 2 or f.slot_bearing_rad == 0.0:
            return f.psi_setpoint_rad
        rank = mates.index(sysid)
        side = 1.0 if rank % 2 == 0 else -1.0
        return f.psi_setpoint_rad + side * f.slot_bearing_rad * (rank // 2 + 1)

    # -- views ---------------------------------------------------------------------------------

    def alerts(self, t_s: float) -> list[Alert]:
        """The swarm's alerts plus a lost camera (no frame for CAMERA_LOST_S: its blimp
        cannot see, so it searches), a frozen one (the same image for over CAMERA_FROZEN_S:
        it searches too) and a lost link (no telemetry for LINK_LOST_S)."""
        out = self.swarm.alerts()
        for sysid, text in self.incompatible.items():
            out.append(Alert(AlertKind.INCOMPATIBLE, sysid, text, 0.0))
        for sysid, st in self.status.items():
            if t_s >= CAMERA_LOST_S and (st.last_frame_s is None
                                         or t_s - st.last_frame_s > CAMERA_LOST_S):
                since = st.last_frame_s if st.last_frame_s is not None else 0.0
                out.append(Alert(AlertKind.CAMERA_LOST, sysid,
                                 f"blimp {sysid}: no camera frames", since))
            elif (st.frozen_since_s is not None and st.last_frame_s is not None
                  and st.last_frame_s - st.frozen_since_s > CAMERA_FROZEN_S):
                out.append(Alert(AlertKind.CAMERA_FROZEN, sysid,
                                 f"blimp {sysid}: camera frozen (the same image again and again)",
                                 st.frozen_since_s))
            tel = st.telemetry
            problem = self.link_problems.get(sysid)
            if problem is not None or (t_s >= LINK_LOST_S and (tel is None
                                                               or t_s - tel.t_s > LINK_LOST_S)):
                since = tel.t_s if tel is not None else 0.0
                text = f"blimp {sysid}: no telemetry" + (f" ({problem})" if problem else "")
                out.append(Alert(AlertKind.LINK_LOST, sysid, text, since))
        return out

    def operator_view(self, t_s: float, poses: dict[int, Pose] | None = None) -> OperatorView:
        return OperatorView(t_s, self.cfg.order, self.swarm.leader, poses or {},
                            tuple(self.alerts(t_s)), self.swarm.pending)

    def role_message_fields(self, time_ms: int) -> dict:
        return self.swarm.role_message(time_ms)


# ---------------------------------------------------------------------------------------------
# I/O: cameras, session log, the asyncio loop

def camera_source(text: str) -> int | str:
    return int(text) if text.strip().isdigit() else text


class CameraReader(threading.Thread):
    """Reads one camera in its own thread (cv2.VideoCapture, FFMPEG for URLs and files) and
    keeps only the newest frame. A dead or missing camera is retried every retry_s; the event
    loop only ever looks at `latest()` and never waits on it."""

    def __init__(self, source: str, retry_s: float = 2.0, timeout_ms: int = 3000):
        super().__init__(daemon=True, name=f"camera {source}")
        # a dead camera is an alert (Pipeline.alerts), not a line on stderr every retry
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        cv2.setLogLevel(2)  # errors only (OpenCV log levels: 0 silent .. 6 verbose)
        self.source = camera_source(source)
        self.retry_s = retry_s
        self.timeout_ms = timeout_ms
        self._lock = threading.Lock()
        self._latest: tuple[int, float, np.ndarray] | None = None
        self._stop = threading.Event()
        self.seq = 0
        self.opened = False
        self.failures = 0

    def _open(self) -> cv2.VideoCapture:
        if isinstance(self.source, int):
            return cv2.VideoCapture(self.source)
        return cv2.VideoCapture(self.source, cv2.CAP_FFMPEG,
                                [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, self.timeout_ms,
                                 cv2.CAP_PROP_READ_TIMEOUT_MSEC, self.timeout_ms])

    def run(self) -> None:
        while not self._stop.is_set():
            cap = self._open()
            self.opened = cap.isOpened()
            if not self.opened:
                self.failures += 1
                cap.release()
                self._stop.wait(self.retry_s)
                continue
            pace = 0.0
            if isinstance(self.source, str) and Path(self.source).is_file():
                fps = cap.get(cv2.CAP_PROP_FPS)
                pace = 1.0 / fps if fps and fps > 0 else 1.0 / 30
            while not self._stop.is_set():
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                with self._lock:
                    self.seq += 1
                    self._latest = (self.seq, time.monotonic(), frame)
                if pace:
                    self._stop.wait(pace)
            cap.release()
            self.opened = False
            self.failures += 1
            self._stop.wait(self.retry_s)

    def latest(self) -> tuple[int, float, np.ndarray] | None:
        with self._lock:
            return self._latest

    def stop(self) -> None:
        self._stop.set()


class SessionLog:
    """`<dir>/session.tlog`: every MAVLink packet sent or received, each preceded by its time
    as a big-endian uint64 in microseconds since the Unix epoch (the .tlog format of
    MAVProxy/QGroundControl). `<dir>/frames.jsonl`: one line per camera frame with its times
    and detections. The tlog is unbuffered and each record (stamp + packet) goes to the kernel in
    one write, so a killed process (kill -9) leaves only whole records on disk. Other file names
    may be given (frames_name None: no frames file, as for a lockstep trial)."""

    def __init__(self, folder: str | Path, tlog_name: str = "session.tlog",
                 frames_name: str | None = "frames.jsonl"):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.tlog_path = self.folder / tlog_name
        self.frames_path = self.folder / frames_name if frames_name else None
        self._tlog = open(self.tlog_path, "ab", buffering=0)  # noqa: SIM115 - closed in close()
        self._frames = (open(self.frames_path, "a", encoding="utf-8")  # noqa: SIM115
                        if self.frames_path else None)

    def packet(self, data: bytes, unix_s: float | None = None) -> None:
        stamp = int((time.time() if unix_s is None else unix_s) * 1e6)
        record = memoryview(struct.pack(">Q", stamp) + bytes(data))
        while record:                  # a regular file takes it whole; loop on a short write
            record = record[self._tlog.write(record):]

    def frame(self, observer: int, seq: int, t_s: float, captured_s: float,
              detections: list[Detection]) -> None:
        line = {"observer": observer, "seq": seq, "t_s": round(t_s, 6),
                "captured_s": round(captured_s, 6), "unix_s": round(time.time(), 6),
                "detections": [asdict(d) for d in detections]}
        if self._frames is not None:
            self._frames.write(json.dumps(line) + "\n")

    def flush(self) -> None:
        self._tlog.flush()
        if self._frames is not None:
            self._frames.flush()

    def close(self) -> None:
        self._tlog.close()
        if self._frames is not None:
            self._frames.close()


@dataclass
class LoopStats:
    frames: int = 0
    bad_frames: int = 0
    messages: int = 0
    bad_messages: int = 0
    control_steps: int = 0
    errors: int = 0


MAV_COMP_ID_LOG = 155        # common.xml "Logging component": the estimate records' component
RECORD_NAME_LEN = 10         # NAMED_VALUE_FLOAT / _INT name: char[10]


class EstimateRecorder:
    """What the pipeline estimated at one control step, as log-only MAVLink records (written to
    the session log, never sent to a blimp), system gcs_sysid, component MAV_COMP_ID_LOG,
    time_boot_ms = session time: NAMED_VALUE_INT "leader" (the leader's sysid, 0 for none), and
    for every blimp that follows or searches for another: NAMED_VALUE_INT "v_<obs>_<tgt>" (1:
    its camera track of tgt is valid, 0: not) and, while it has a track at all, NAMED_VALUE_FLOAT
    "d_<obs>_<tgt>" [m] and "psi_<obs>_<tgt>" [rad] (eqs 1-3). A name over 10 characters (sysids
    above 99) is not written."""

    def __init__(self, dialect: Any, gcs_sysid: int):
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=gcs_sysid, srcComponent=MAV_COMP_ID_LOG)

    def _pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def packets(self, pipeline: Pipeline, t_s: float, time_ms: int) -> list[bytes]:
        d, swarm, ms = self.dialect, pipeline.swarm, time_ms & 0xFFFFFFFF
        out = [self._pack(d.MAVLink_named_value_int_message(ms, b"leader", swarm.leader))]
        for obs in pipeline.cfg.order:
            tgt = swarm.follows(obs)
            if tgt == 0 or len(f"psi_{obs}_{tgt}") > RECORD_NAME_LEN:
                continue
            est = pipeline.estimate(obs, tgt, t_s)
            valid = est is not None and est.valid
            out.append(self._pack(d.MAVLink_named_value_int_message(
                ms, f"v_{obs}_{tgt}".encode(), int(valid))))
            if est is not None:
                out.append(self._pack(d.MAVLink_named_value_float_message(
                    ms, f"d_{obs}_{tgt}".encode(), est.distance_m)))
                out.append(self._pack(d.MAVLink_named_value_float_message(
                    ms, f"psi_{obs}_{tgt}".encode(), est.bearing_rad)))
        return out


class DialectGate:
    """The connect-time dialect check (docs/dialect.md), for a ground station that holds `links`
    (sysid -> Link), `compat` (sysid -> None when the dialect matches, else the mismatch text)
    and `pipeline`: a blimp not known to match is never sent a setpoint or an arm."""

    links: dict
    compat: dict[int, str | None]
    pipeline: Pipeline

    def request_version(self, sysid: int) -> None:
        """Ask a blimp for AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE), repeated each second
        until it answers."""
        link = self.links.get(sysid)
        if link is not None:
            d = link.dialect
            link.send(d.MAVLink_command_long_message(
                sysid, 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                float(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0))

    def check_version(self, sysid: int, msg: Any) -> str | None:
        """Compare the blimp's dialect checksum with ours; a mismatch stops it being flown and
        raises an alert that says what to flash. Returns the mismatch text or None."""
        text = mavlink_dialect.dialect_mismatch(msg.flight_custom_version, sysid)
        self.compat[sysid] = text
        if text is None:
            self.pipeline.incompatible.pop(sysid, None)
        else:
            self.pipeline.incompatible[sysid] = text
        return text

    def refused(self, sysid: int) -> bool:
        """Not flown: no AUTOPILOT_VERSION yet, or one from another dialect."""
        return sysid not in self.compat or self.compat[sysid] is not None


class GroundStation(DialectGate):
    """The running ground station: links, cameras, the pipeline and the session log in one
    asyncio loop. `operator` is any OperatorSource (ManualInput for the UI by default)."""

    def __init__(self, cfg: SwarmConfig, operator: OperatorSource | None = None,
                 log_dir: str | Path | None = None, links: dict | None = None,
                 cameras: dict | None = None, clock=time.monotonic, arm: bool = False):
        from groundstation.link import Link  # pymavlink import kept out of Pipeline users

        self.cfg = cfg
        self.pipeline = Pipeline(cfg)
        self.operator = operator or ManualInput()
        self.clock = clock
        self.t0 = clock()
        self.log = SessionLog(log_dir) if log_dir is not None else None
        self.estimates = (EstimateRecorder(mavlink_dialect.load(), cfg.gcs_sysid)
                          if self.log else None)
        on_bytes = self.log.packet if self.log else None
        self.links = links if links is not None else {
            b.sysid: Link(b.mavlink_url, b.sysid, cfg.gcs_sysid, cfg.signing_key,
                          on_bytes=on_bytes) for b in cfg.blimps}
        self.cameras = cameras if cameras is not None else {
            b.sysid: CameraReader(b.camera) for b in cfg.blimps}
        self._frame_seq = {s: 0 for s in self.cameras}
        self._setpoint_seq = {b.sysid: 0 for b in cfg.blimps}
        self._opening: set[int] = set()
        self._link_said: dict[int, str | None] = {}  # the link trouble last told (note_link)
        self.rearm: dict[int, tuple[float, float]] = {}  # rebooted blimp -> (since, last try)
        self.events: list[str] = []        # what notify() told the operator, with times
        # connect-time compatibility check (docs/dialect.md): sysid -> None (dialect matches)
        # or the mismatch text; a blimp not known to match is never sent a setpoint or an arm
        self.compat: dict[int, str | None] = {}
        self.stats = LoopStats()
        self.poses: dict[int, Pose] = {}   # ground truth for a scripted pilot, in simulation
        self.stop_event = asyncio.Event()
        # `--arm`: each blimp is armed again each second, from its passed dialect check for
        # ARM_WINDOW_S, until it reports armed; the operator's disarm sets this to -inf
        self.arm_until_s = math.inf if arm else -1.0
        self.checked_s: dict[int, float] = {}   # sysid -> when auto_arm_due first found it checked

    def now(self) -> float:
        return self.clock() - self.t0

    # -- tasks -----------------------------------------------------------------------------------

    async def _links_task(self) -> None:
        while not self.stop_event.is_set():
            now = self.now()
            for sysid, link in self.links.items():
                if sysid not in self._opening and link.needs_reopen(now):
                    self._opening.add(sysid)
                    asyncio.get_running_loop().create_task(self._reopen(sysid, link, now))
                for msg in link.poll(now):
                    self._on_message(sysid, msg, now)
                self.note_link(sysid, link)
            await asyncio.sleep(0.005)

    async def _reopen(self, sysid: int, link, now: float) -> None:
        """Open a link in a thread (a serial open or TCP connect may block); a failure is told
        (note_link) and retried after the link's retry_s. Link.open counts reconnections."""
        try:
            await asyncio.to_thread(link.open, now)
        except Exception:  # noqa: BLE001 - a dead link is retried, never fatal
            link.stats.connected = False
        finally:
            self._opening.discard(sysid)
            self.note_link(sysid, link)

    def notify(self, text: str) -> None:
        """A line for the operator: stderr (the console of `blimp-gs fly`) and self.events."""
        self.events.append(f"{self.now():.2f} {text}")
        print(f"blimp-gs: {text}", file=sys.stderr, flush=True)

    def note_link(self, sysid: int, link) -> None:
        """Tell the operator once when a link's trouble changes (Link.last_error: a serial port
        that went away or cannot be opened) and when it works again; the LINK_LOST alert
        carries the reason meanwhile."""
        problem = getattr(link, "last_error", None)
        if problem == self._link_said.get(sysid):
            return
        self._link_said[sysid] = problem
        if problem is None:
            self.pipeline.link_problems.pop(sysid, None)
            self.notify(f"blimp {sysid}: link {link.url} open again")
        else:
            self.pipeline.link_problems[sysid] = problem
            self.notify(f"blimp {sysid}: {problem}; retrying every {link.retry_s:g} s")

    def _rebooted(self, sysid: int, was_armed: bool, now: float) -> None:
        """A blimp restarted in flight (Pipeline.on_telemetry has already put it back in the
        swarm as a follower): tell the operator, check its firmware again (a restart may be a
        new image) and, if it was armed, re-arm it (REARM_TRY_S, for REARM_TIMEOUT_S)."""
        self.compat.pop(sysid, None)
        self.request_version(sysid)
        swarm = self.pipeline.swarm
        lead = f"; blimp {swarm.leader} leads" if swarm.leader != sysid else ""
        self.notify(f"blimp {sysid} rebooted in flight (time since boot went back){lead}; "
                    + ("re-arming it" if was_armed else "it was not armed: left disarmed"))
        if was_armed:
            self.rearm[sysid] = (now, -1e9)

    def _rearm_step(self, sysid: int, tel: Telemetry, now: float) -> None:
        since, tried = self.rearm[sysid]
        if tel.armed:
            del self.rearm[sysid]
            self.notify(f"blimp {sysid} re-armed {now - since:.1f} s after its reboot")
        elif now - since > REARM_TIMEOUT_S:
            del self.rearm[sysid]
            self.notify(f"blimp {sysid} did not re-arm after its reboot: arm it by hand")
        elif self.refused(sysid):
            self.request_version(sysid)        # arms once its AUTOPILOT_VERSION matches
        elif now - tried >= REARM_TRY_S:
            self.rearm[sysid] = (since, now)
            self.send_arm(sysid, True)

    def _on_message(self, sysid: int, msg: Any, now: float) -> None:
        self.stats.messages += 1
        try:
            kind = msg.get_type()  # the one string comparison, at the edge
            if kind == "BLIMP_STATE" and msg.get_srcSystem() == sysid:
                tel = telemetry_from_state(msg, now)
                st = self.pipeline.status.get(sysid)
                was_armed = bool(st and st.telemetry and st.telemetry.armed)
                if self.pipeline.on_telemetry(sysid, tel):
                    self._rebooted(sysid, was_armed, now)
                if sysid in self.rearm:
                    self._rearm_step(sysid, tel, now)
            elif kind == "AUTOPILOT_VERSION" and msg.get_srcSystem() == sysid:
                self.check_version(sysid, msg)
        except (AttributeError, TypeError, ValueError):
            self.stats.bad_messages += 1

    async def _vision_task(self) -> None:
        while not self.stop_event.is_set():
            for sysid, cam in self.cameras.items():
                got = cam.latest()
                if got is None or got[0] == self._frame_seq[sysid]:
                    continue
                seq, captured, frame = got
                self._frame_seq[sysid] = seq
                self.process_frame(sysid, seq, frame, captured - self.t0)
            await asyncio.sleep(0.004)

    def process_frame(self, sysid: int, seq: int, frame: Any, captured_s: float) -> None:
        """One frame through the pipeline; nothing a frame contains can raise out of here."""
        t = self.now()
        try:
            if not isinstance(frame, np.ndarray) or frame.ndim != 3:
                self.stats.bad_frames += 1
                frame = None
            dets = self.pipeline.on_frame(sysid, t, frame)
            self.stats.frames += 1
            if self.log:
                self.log.frame(sysid, seq, t, captured_s, dets)
        except Exception:  # noqa: BLE001 - one bad frame must not stop the swarm
            self.stats.errors += 1

    async def _control_task(self) -> None:
        period = 1.0 / self.cfg.formation.control_rate_hz
        next_hb = next_role = 0.0
        while not self.stop_event.is_set():
            now = self.now()
            try:
                self.control_once(now)
                if now >= next_role:
                    self.send_roles(now)
                    next_role = now + 0.5
                if now >= next_hb:
                    for sysid, link in self.links.items():
                        if sysid not in self.compat:
                            self.request_version(sysid)
                        link.send_heartbeat()
                        link.send_timesync(now)
                        link.send_ping(now)
                        if self.auto_arm_due(sysid, now):
                            self.send_arm(sysid, True)
                    next_hb = now + 1.0
                    if self.log:
                        self.log.flush()
            except Exception:  # noqa: BLE001 - keep flying on a bug in one step
                self.stats.errors += 1
            await asyncio.sleep(max(0.0, period - (self.now() - now)))

    def control_once(self, now: float) -> dict[int, Setpoint]:
        view = self.pipeline.operator_view(now, self.poses)
        out = self.operator.poll(view)
        setpoints = self.pipeline.step(now, out)
        for sysid, sp in setpoints.items():
            self.send_setpoint(sysid, sp, now)
        if self.log and self.estimates:        # every control step: eqs 1-3 estimates, leader
            for packet in self.estimates.packets(self.pipeline, now, int(now * 1000)):
                self.log.packet(packet)
        self.stats.control_steps += 1
        return setpoints

    def auto_arm_due(self, sysid: int, now: float) -> bool:
        """`blimp-gs fly --arm`: whether to send blimp sysid the arm command again (once a
        second): its dialect check passed at most ARM_WINDOW_S ago and it does not report
        armed. A slow or lossy link may answer the version request late: the window starts
        then, not at the ground station's start."""
        if self.refused(sysid) or now > self.arm_until_s:
            return False
        since = self.checked_s.setdefault(sysid, now)
        tel = self.pipeline.status[sysid].telemetry if sysid in self.pipeline.status else None
        return now - since <= ARM_WINDOW_S and not (tel is not None and tel.armed)

    def send_setpoint(self, sysid: int, sp: Setpoint, now: float) -> None:
        link = self.links.get(sysid)
        if link is None or self.refused(sysid):
            return
        d = link.dialect
        self._setpoint_seq[sysid] = (self._setpoint_seq[sysid] + 1) & 0xFFFF
        link.send(d.MAVLink_blimp_setpoint_message(
            int(now * 1000) & 0xFFFFFFFF, sysid, 1, int(sp.mode), sp.force_x_n, sp.force_z_n,
            sp.torque_z_nm, sp.pitch_rad, sp.height_m, self._setpoint_seq[sysid]))

    def send_arm(self, sysid: int, arm: bool) -> None:
        """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM to one blimp."""
        link = self.links.get(sysid)
        if link is not None and not (arm and self.refused(sysid)):
            link.send(link.dialect.MAVLink_command_long_message(
                sysid, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0))

    def send_roles(self, now: float) -> None:
        fields_ = self.pipeline.role_message_fields(int(now * 1000))
        for link in self.links.values():
            link.send(link.dialect.MAVLink_blimp_swarm_role_message(**fields_))

    # -- run -------------------------------------------------------------------------------------

    async def run(self, duration_s: float | None = None) -> LoopStats:
        """Fly until stop_event (Ctrl-C / SIGTERM in the main thread) or duration_s; then send
        HOLD to every blimp, stop the cameras and close the log."""
        loop = asyncio.get_running_loop()
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, self.stop_event.set)
                except (NotImplementedError, RuntimeError):
                    pass
        for cam in self.cameras.values():
            if isinstance(cam, threading.Thread) and not cam.is_alive():
                cam.start()
        tasks = [asyncio.create_task(t()) for t in (self._links_task, self._vision_task,
                                                     self._control_task)]
        try:
            if duration_s is None:
                await self.stop_event.wait()
            else:
                try:
                    await asyncio.wait_for(self.stop_event.wait(), duration_s)
                except TimeoutError:
                    pass
        finally:
            self.stop_event.set()
            await asyncio.gather(*tasks, return_exceptions=True)
            self.shutdown()
            if threading.current_thread() is threading.main_thread():
                for sig in (signal.SIGINT, signal.SIGTERM):
                    try:
                        loop.remove_signal_handler(sig)
                    except (NotImplementedError, RuntimeError):
                        pass
        return self.stats

    def shutdown(self) -> None:
        for sysid in self.cfg.order:  # leave every blimp holding height
            try:
                self.send_setpoint(sysid, hold_setpoint(sysid), self.now())
            except Exception:  # noqa: BLE001
                pass
        for cam in self.cameras.values():
            if hasattr(cam, "stop"):
                cam.stop()
        for link in self.links.values():
            link.close()
        if self.log:
            self.log.close()

