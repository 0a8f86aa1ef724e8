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
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import mavlink_dialect
from groundstation import formation
from groundstation.config import SwarmConfig
from groundstation.control import (
    FollowerState,
    Setpoint,
    SetpointMode,
    hold_setpoint,
)
from groundstation.delay import OwnMotion, airframe_model
from groundstation.estimate import Tracker, TrackEstimate, TrackParams
from groundstation.events import AlertCleared, AlertRaised, EventStream
from groundstation.layout import LayoutEstimate, SwarmLayout
from groundstation.lens import undistort_detection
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
from groundstation.recording import JPEG_SOI, VideoRecorder
from groundstation.swarm import Alert, AlertKind, Role, Swarm, SwitchAssistant
from groundstation.vision import BlimpDetector, Detection, targets_for

TELEMETRY_STALE_S = 1.0
SESSION_INFO = "session.json"   # a session folder's start time and swarm (blimp-log replay)
DEFAULT_VIDEO_MAX_BYTES = 1 << 30
BAD_FRAME: list = []       # Pipeline.detect's answer for a frame OpenCV cannot take (by identity)
CAMERA_LOST_S = 2.0
CAMERA_JOIN_S = 1.0       # at shutdown, each camera thread gets this long to leave its read
CAMERA_FROZEN_S = 1.0     # byte-identical frames for longer than this: a frozen camera
FROZEN_SAMPLE_STRIDE = 8  # frames are compared on every 8th row and column (1/64 of the pixels)
LINK_LOST_S = 3.0
REBOOT_BACKSTEP_MS = 500  # BLIMP_STATE.time_boot_ms going back by more: the blimp restarted
ARM_WINDOW_S = 5.0        # `--arm`: arm commands for this long after a blimp's dialect check
REARM_TRY_S = 0.5         # after a reboot in flight: an arm command this often ...
REARM_TIMEOUT_S = 10.0    # ... for at most this long
STRICT_ENV = "BLIMP_GS_STRICT"   # "1": a controller exception is raised, not held (the tests)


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


def is_latency(value: float) -> bool:
    """A link latency the own-motion model may take: a finite number of seconds >= 0."""
    return math.isfinite(value) and value >= 0.0


def telemetry_from_state(msg: Any, t_s: float) -> Telemetry:
    """A BLIMP_STATE message -> Telemetry (fields as in blimp.xml)."""
    return Telemetry(t_s, float(msg.height_m), float(msg.climb_rate_m_s), float(msg.roll_rad),
                     float(msg.pitch_rad), float(msg.yaw_rad), float(msg.yaw_rate_rad_s),
                     bool(msg.armed), int(msg.mode), int(msg.failsafe), tuple(msg.rotor),
                     int(msg.time_boot_ms))


PREDICT_FRAME_AGE_MAX_S = 0.25  # a track its camera has not updated this long is not predicted
REASSIGN_EVERY_S = 1.0    # slot assignment reconsidered this often (Pipeline.slot_for) ...
REASSIGN_GAIN_M = 0.3     # ... and changed only for a gain this large (summed distance)
TREE_REPLAN_S = 2.0       # the follow tree re-planned this often (Pipeline._plan_tree) ...
TREE_VIEW_RAD = 0.4        # ... to a blimp it sees this near its camera's axis, or that the
                          # layout places there (one that holds a track of whom it follows:
                          # only to one it sees there)
TREE_HOLD_S = 5.0         # ... a blimp re-targeted no sooner again unless it lost its target
JOIN_MIN_RANGE_FRACTION = 0.8   # a follower of a follower joins the leader no nearer (can_join)


@dataclass
class BlimpStatus:
    """Everything the pipeline knows about one blimp (for control, logs and the UI)."""
    sysid: int
    telemetry: Telemetry | None = None
    slot: formation.SlotState = field(default_factory=formation.SlotState)  # formation.py
    last_detections: list[Detection] = field(default_factory=list)
    frames: int = 0
    bad_frames: int = 0
    last_frame_s: float | None = None
    setpoint: Setpoint | None = None
    frame_sample: bytes | None = None   # sparse pixel sample of the last frame (frozen check)
    frozen_since_s: float | None = None  # time of the image the frames keep repeating
    frozen_frames: int = 0
    controller_error: str | None = None  # the last step's exception, while it keeps failing
    # a follower's: slot, separating, holding, pre-turn or fallback (formation.py)
    slot_mode: str = ""


class Pipeline:
    """One swarm's ground-station logic, stepped with time passed in."""

    def __init__(self, cfg: SwarmConfig, track_params: TrackParams | None = None,
                 stick_scale: StickScale | None = None, strict: bool | None = None):
        self.cfg = cfg
        f = cfg.formation
        params = track_params or TrackParams(bridge_s=f.track_bridge_s)
        self.detectors = {b.sysid: BlimpDetector(targets_for(b.sysid, cfg.blimps))
                          for b in cfg.blimps}
        # cameras whose lens distorts: their detections are undistorted before eqs 1-3
        self._lenses = {b.sysid: b.calibration for b in cfg.blimps if b.calibration.distorted}
        self.trackers = {b.sysid: Tracker(b.sysid, b.calibration,
                                          [o.sysid for o in cfg.blimps if o.sysid != b.sysid],
                                          params)
                         for b in cfg.blimps}
        self.events = EventStream()          # what happens, typed (groundstation/events.py)
        self.swarm = Swarm(cfg.order, cfg.initial_leader, f.search_timeout_s, self.events,
                           switch_timeout_s=f.switch_timeout_s,
                           keep_tracks=f.handover_keep_tracks)
        self.handover_turning = False     # the automatic handover turned the leader this step
        self.assistant = SwitchAssistant(f.assistant_turn_rate_rad_s, hold_s=f.assistant_hold_s)
        self.status = {b.sysid: BlimpStatus(b.sysid) for b in cfg.blimps}
        self.incompatible: dict[int, str] = {}   # sysid -> what to flash (docs/dialect.md)
        self.link_problems: dict[int, str] = {}  # sysid -> why its link is down (Link.last_error)
        self.reboots: dict[int, int] = {}        # sysid -> restarts seen in this session
        self.scale = stick_scale or StickScale(force_x_max_n=cfg.gains.force_x_max_n)
        self.last_command = OperatorCommand()
        self.now_s = 0.0
        # a controller exception is raised (tests: BLIMP_GS_STRICT=1) or counted and alerted
        self.strict = strict if strict is not None else os.environ.get(STRICT_ENV) == "1"
        self.controller_errors = 0
        self._own_alert_keys: dict[tuple[AlertKind, int], Alert] = {}
        # the swarm layout (layout.py): it places the followers for their slots and separation
        self.ahead = {b.sysid: b.envelope_length_m / 2.0 for b in cfg.blimps}
        self.layout = SwarmLayout(cfg.order, self.swarm.leader,
                                  {b.sysid: b.calibration for b in cfg.blimps}, self.ahead)
        self.layout_errors = 0
        self.layout_error: str | None = None
        self._layout_now: LayoutEstimate | None = None   # this control step's
        self._layout_step_s: float | None = None          # ... made at this time
        # slots: per target, its followers -> slot index (formation.assign_slots)
        self.slots: dict[int, dict[int, int]] = {}
        self.look_round = formation.LookRound()     # the start-up look-round (formation.py)
        self._slot_key: dict[int, tuple] = {}        # per target: (leader, its followers)
        self._next_assign_s: dict[int, float] = {}
        self._assigned_at: dict[int, float] = {}      # per target: the step it was done at
        self._shape: dict[int, tuple[formation.Slot, ...]] = {}
        # the follow tree (formation.follow_tree), for more followers than the leader takes
        self._tree_leader = self.swarm.leader
        self._tree_next_s = 0.0
        self._tree_planned = False         # a plan has placed every follower (_assign_slots)
        self._tree_changed: dict[int, float] = {}
        # the slot each non-leader flew at its last control step (the experiment scores it)
        self.flown_slot: dict[int, formation.Slot] = {}
        # the radio's dead time (delay.py): each blimp's gyro rate and the setpoints sent to it
        # (on_setpoint), and its link's latency each way (the GroundStation sets both)
        self.own_motion = {b.sysid: OwnMotion(airframe_model(cfg.gains)) for b in cfg.blimps}
        self.latency_s: dict[int, float] = {}
        # whose latency switched the prediction on (with a minimum of 0: everyone's, always)
        self._compensated: set[int] = (set(self.own_motion)
                                       if cfg.gains.latency_compensation_min_s == 0.0 else set())

    # -- inputs ------------------------------------------------------------------------------

    def on_frame(self, observer: int, t_s: float, frame_bgr: np.ndarray | None,
                 detected: list[Detection] | None = None) -> list[Detection]:
        """Detect every other blimp in observer's frame and update its tracks. A bad frame is
        counted and treated as a frame that shows nothing; so is a repeated one (byte-identical
        to the frame before it on a sparse sample: a live sensor's noise never repeats, so it
        carries no new measurement and must not keep a track alive). None: the camera gave no
        frame (the tracks age; no frame for CAMERA_LOST_S is an alert). `detected`: this
        frame's detections, made already by `detect` (another thread, as the replay does)."""
        st = self.status[observer]
        dets: list[Detection] = []
        if frame_bgr is not None and not self._repeated(st, t_s, frame_bgr):
            made = detected if detected is not None else self.detect(observer, frame_bgr)
            if made is BAD_FRAME:
                st.bad_frames += 1
            else:
                lens = self._lenses.get(observer)
                dets = made if lens is None else [undistort_detection(d, lens) for d in made]
        tel = st.telemetry
        yaw_rate = tel.yaw_rate_rad_s if tel is not None and t_s - tel.t_s < TELEMETRY_STALE_S \
            else 0.0
        if yaw_rate != 0.0 and self.compensates(observer):
            # the rate at the frame's time, not as it was one downlink latency before arrival
            latency = self.latency_s.get(observer, 0.0)
            got = self.own_motion[observer].motion(t_s, t_s, latency, latency, "frames")
            yaw_rate = got.rate_rad_s if got is not None else yaw_rate
        self.trackers[observer].update(t_s, dets, yaw_rate)
        self._layout_call(self.layout.on_detections, observer, t_s, dets)
        if frame_bgr is not None:
            st.frames += 1
            st.last_frame_s = t_s
        st.last_detections = dets
        return dets

    def detect(self, observer: int, frame_bgr: np.ndarray) -> list[Detection]:
        """observer's detector on one frame; BAD_FRAME where OpenCV cannot take it. Only one
        thread at a time may detect for one observer (its detector keeps buffers)."""
        try:
            return self.detectors[observer].detect(frame_bgr)
        except cv2.error:
            return BAD_FRAME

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
        self.own_motion[sysid].on_yaw_rate(tel.t_s, tel.yaw_rate_rad_s)
        self._layout_call(self.layout.on_telemetry, sysid, tel.t_s, tel.yaw_rad,
                          tel.yaw_rate_rad_s, tel.height_m)
        if (prev is None or prev.time_boot_ms < 0 or tel.time_boot_ms < 0
                or tel.time_boot_ms + REBOOT_BACKSTEP_MS >= prev.time_boot_ms):
            return False
        self.reboots[sysid] = self.reboots.get(sysid, 0) + 1
        self._layout_call(self.layout.on_reboot, sysid)
        st.slot = replace(st.slot, follower=FollowerState(), following=0, last_step_s=None)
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

    def can_follow(self, observer: int, target: int, t_s: float) -> bool:
        """observer could follow target by its camera now: a valid track with a range
        measured (not bearing-only) no nearer than JOIN_MIN_RANGE_FRACTION of d_setpoint (a
        blimp right in front, seen past, is no place to follow from)."""
        est = self.estimate(observer, target, t_s)
        f = self.cfg.formation
        return (est is not None and est.valid and est.seen
                and est.distance_sigma_m <= f.range_sigma_max_m
                and est.distance_m >= JOIN_MIN_RANGE_FRACTION * f.d_setpoint_m)

    def can_follow_in_view(self, observer: int, target: int, t_s: float) -> bool:
        """can_follow, with target within TREE_VIEW_RAD of observer's camera axis: one seen
        near the frame's edge (the half field of view is 0.61 rad) leaves it at the next turn
        of either blimp (docs/experiment.md "Six blimps: a seen parent in view")."""
        return (self.can_follow(observer, target, t_s)
                and abs(self.estimate(observer, target, t_s).bearing_rad) <= TREE_VIEW_RAD)

    def can_see(self, observer: int, target: int, t_s: float) -> bool:
        """observer can follow target by its camera now, in view (can_follow_in_view), or the
        layout places target there: no nearer than JOIN_MIN_RANGE_FRACTION of d_setpoint, no
        farther than regroup_range_max_m, within TREE_VIEW_RAD of its camera's axis (the follow
        tree's candidates)."""
        if self.can_follow_in_view(observer, target, t_s):
            return True
        est = self._layout_now
        line = formation.sight_line(est.blimps.get(observer), est.blimps.get(target),
                                    self.ahead[observer]) if est is not None else None
        return self._in_reach(line, TREE_VIEW_RAD)

    def _in_reach(self, line: tuple[float, float] | None, bearing_max_rad: float) -> bool:
        """A layout sight line (range, bearing) to a blimp one could follow: the join range up
        to regroup_range_max_m, within bearing_max_rad of the camera's axis."""
        f = self.cfg.formation
        return (line is not None
                and JOIN_MIN_RANGE_FRACTION * f.d_setpoint_m <= line[0] <= f.regroup_range_max_m
                and abs(line[1]) <= bearing_max_rad)

    def can_join(self, observer: int, target: int, t_s: float) -> bool:
        """observer may take target as whom it follows now: can_follow, or the regroup from
        the layout."""
        return self.can_follow(observer, target, t_s) or self._regroup(observer, target)

    @property
    def look_round_returns(self) -> bool:
        """The look-round brings the leader back to rest on its heading ([formation]
        look_round_return; "auto": where the follow tree plans)."""
        mode = self.cfg.formation.look_round_return
        return mode == "on" or (mode == "auto" and self.tree_active)

    @property
    def tree_active(self) -> bool:
        """More blimps follow than the leader takes: the follow tree plans who follows whom."""
        return len(self.cfg.order) - 1 > self.cfg.formation.tree_leader_children

    def _plan_tree(self, t_s: float) -> None:
        """formation.follow_tree every TREE_REPLAN_S from the layout, while no switch is pending
        (and from TREE_REPLAN_S after the lead changed): each blimp whose planned target differs
        is re-targeted, unless it was less than TREE_HOLD_S ago and it still holds a valid
        track of whom it follows, or it holds a valid track of whom it follows and could not
        follow the planned one by its camera in view (can_follow_in_view): a seen target is
        never traded for one the layout merely places, nor for one at the frame's edge; both
        lost blimps (docs/experiment.md "The tree after a hand-over" and "Six blimps: a seen
        parent in view"). Neither holds a blimp whose chain is deeper than tree_depth_max."""
        leader = self.swarm.leader
        if not self.tree_active:
            return
        if self.swarm.pending or leader != self._tree_leader:
            self._tree_leader, self._tree_next_s = leader, t_s + TREE_REPLAN_S
            return
        est = self._layout_now
        if t_s < self._tree_next_s or est is None:
            return
        self._tree_next_s = t_s + TREE_REPLAN_S
        followers = tuple(s for s in self.cfg.order if s != leader)
        places = {s: (est.blimps[s].x_m, est.blimps[s].y_m) for s in followers
                  if s in est.blimps and est.blimps[s].observable}
        current = {s: self.swarm.follows(s) for s in followers}
        self._tree_planned = self._tree_planned or len(places) == len(followers)
        plan = formation.follow_tree(self.cfg.formation, leader, followers, places,
                                     lambda o, g: self.can_see(o, g, t_s), current)
        depth_max = self.cfg.formation.tree_depth_max
        actual = dict(current)      # who follows whom as this pass leaves it (nearest first)
        for s, target in plan.items():
            if target == current[s]:
                continue
            # a chain deeper than tree_depth_max (the lead passed on, or a parent moved
            # deeper) takes the plan's target whatever it keeps
            keep = (formation.chain_depth(actual, leader, s) <= depth_max
                    and self.has_track(s, current[s], t_s))
            if keep and t_s - self._tree_changed.get(s, -math.inf) < TREE_HOLD_S:
                continue
            if keep and not self.can_follow_in_view(s, target, t_s):
                continue        # a seen target for one only placed, or at the frame's edge
            if target != leader and formation.chain_depth(actual, leader, target) >= depth_max:
                continue        # its parent was kept deeper than the plan put it
            self.swarm.retarget(s, target, t_s)
            self._tree_changed[s] = t_s
            actual[s] = target

    def _regroup(self, observer: int, target: int) -> bool:
        """The last step's swarm layout places target where observer can turn to it and
        follow: the join range up to regroup_range_max_m, within regroup_turn_max_rad."""
        f, lay = self.cfg.formation, self._layout_now
        if f.regroup_turn_max_rad <= 0.0 or lay is None:
            return False
        own, tgt = lay.blimps.get(observer), lay.blimps.get(target)
        if own is None or tgt is None or not own.observable or not tgt.observable:
            return False
        return self._in_reach(formation.sight_line(own, tgt, self.ahead[observer]),
                              f.regroup_turn_max_rad)

    # -- the control step --------------------------------------------------------------------

    def step(self, t_s: float, operator: OperatorOutput | None = None) -> dict[int, Setpoint]:
        """Roles, the switch and one setpoint per blimp at time t_s."""
        self.now_s = t_s
        out = operator or OperatorOutput(OperatorCommand())
        if out.cancel_switch:
            self.swarm.cancel_switch(t_s)
        if out.ignore_proposal:
            self.assistant.ignore(t_s)
        if out.accept_proposal:
            proposal = self.assistant.accept(t_s)
            if proposal is not None:
                self.swarm.request_switch(proposal.new_leader, t_s, "assistant")
        if out.leader_request:
            self.swarm.request_switch(out.leader_request, t_s, "operator")
        self.swarm.tick(t_s, lambda o, g: self.sees(o, g, t_s),
                        lambda o, g: self.has_track(o, g, t_s),
                        lambda o, g: self.can_join(o, g, t_s))
        leader = self.swarm.leader
        tel = self.fresh_telemetry(leader, t_s)
        self.last_command = out.command
        # the paper's law needs no layout, only an automatic handover
        need = self.cfg.formation.shape != "paper" or (
            self.swarm.pending and self.cfg.formation.handover == "auto")
        self._layout_now = self.layout_at(t_s) if need else None
        self._layout_step_s = t_s if need else None
        self.handover_turning = False
        self._plan_tree(t_s)
        est = self._layout_now
        lateral = ({k: b.y_m for k, b in est.blimps.items() if b.placed}
                   if est is not None else None)
        self.assistant.update(t_s, self.cfg.order, leader, out.command.yaw,
                              tel.yaw_rate_rad_s if tel else None,
                              self.swarm.following, lateral)
        setpoints = {}
        for sysid in self.cfg.order:
            try:
                sp = self._setpoint(sysid, t_s, out.command).finite()
                self.status[sysid].controller_error = None
            except Exception as exc:
                # never a silent HOLD: counted, raised where strict (the tests), else HOLD with
                # the CONTROLLER_ERROR alert standing until a step succeeds
                self.controller_errors += 1
                self.status[sysid].controller_error = f"{type(exc).__name__}: {exc}"
                self.status[sysid].slot_mode = ""      # HOLD: no formation mode
                if self.strict:
                    raise
                sp = hold_setpoint(sysid)
            self.status[sysid].setpoint = sp
            setpoints[sysid] = sp
        self._note_alerts(t_s)
        # the layout follows the lead at the step it changes; its estimate is made where read
        self._layout_call(self.layout.set_leader, self.swarm.leader)
        return setpoints

    def layout_at(self, t_s: float, leader: int | None = None) -> LayoutEstimate | None:
        """The swarm layout predicted to t_s, in the current leader's frame (or `leader`'s:
        the replay scores a step in the frame the live step used)."""
        return self._layout_call(self.layout.estimate, t_s,
                                 self.swarm.leader if leader is None else leader)

    def layout_now(self, t_s: float) -> LayoutEstimate | None:
        """The layout estimate of the control step at t_s: the one the formation used (None where
        it failed), not made again; where the step made none (shape "paper", or t_s is not the
        last step's time), layout_at(t_s)."""
        if self._layout_step_s == t_s:
            return self._layout_now
        return self.layout_at(t_s)

    def _layout_call(self, fn, *args):
        """The layout is an estimate only: an exception in it never stops the flight (it is
        counted, and raised where strict, as a controller's)."""
        try:
            out = fn(*args)
            self.layout_error = None
            return out
        except Exception as exc:
            self.layout_errors += 1
            self.layout_error = f"{type(exc).__name__}: {exc}"
            if self.strict:
                raise
            return None

    def _setpoint(self, sysid: int, t_s: float, command: OperatorCommand) -> Setpoint:
        """The leader's from the operator's sticks; every other blimp's from the formation."""
        st = self.status[sysid]
        if self.swarm.role(sysid) is Role.LEADER:
            self.flown_slot.pop(sysid, None)
            st.slot = formation.leader_state(st.slot, t_s)
            st.slot_mode = ""
            tel = self.fresh_telemetry(sysid, t_s)
            self.look_round, command = formation.look_round_step(
                self.look_round, self.cfg.formation, sysid, tel.yaw_rad if tel else None,
                command, t_s, tel.yaw_rate_rad_s if tel else None, self.look_round_returns)
            command = self._handover(sysid, command, tel, t_s)
            scale = self.scale
            if self.status[sysid].slot_mode == "handover":    # the handover turns it
                scale = replace(scale, torque_z_max_nm=self.cfg.formation.handover_torque_nm)
            return operator_setpoint(command, sysid, scale)
        target = self.swarm.follows(sysid)
        tel = self.fresh_telemetry(sysid, t_s)
        target_tel = self.fresh_telemetry(target, t_s) if target in self.status else None
        slot = self.flown_slot[sysid] = self.slot_for(sysid, target, t_s)
        est = self._layout_now
        cmd = formation.slot_command(
            self.cfg.formation, slot, self.ahead[sysid],
            est.blimps.get(sysid) if est is not None else None,
            est.blimps.values() if est is not None else (),
            est.blimps.get(target) if est is not None and target != est.leader else None,
            hold=sysid == self.swarm.pending)
        following = self.swarm.role(sysid) is Role.FOLLOWER
        track = self._predicted(sysid, target, t_s)
        line = formation.sight_line(est.blimps.get(sysid), est.blimps.get(target),
                                    self.ahead[sysid]) if est is not None else None
        if est is not None and cmd.mode != "separating" and self.swarm.regroups(sysid):
            cmd = formation.pre_turn(self.cfg.formation, cmd, formation.sight_line(
                est.blimps.get(sysid), est.blimps.get(self.swarm.leader), self.ahead[sysid]))
        inputs = formation.SlotInputs(
            following=following, target=target, track=track,
            own_height_m=tel.height_m if tel else None,
            own_pitch_rad=tel.pitch_rad if tel else 0.0,
            own_yaw_rate_rad_s=tel.yaw_rate_rad_s if tel else None,
            target_height_m=target_tel.height_m if target_tel else None,
            slot_bearing_rad=cmd.bearing_rad, slot_range_m=cmd.range_m, predicted=line,
            target_force_n=self._target_force(sysid, target))
        st.slot, sp = formation.step(st.slot, self.cfg.gains, self.cfg.formation, sysid, inputs,
                                     t_s)
        st.slot_mode = cmd.mode if following and track is not None and track.valid else ""
        return sp

    def on_setpoint_sent(self, sysid: int, t_s: float, mode: int, torque_nm: float,
                         force_n: float) -> None:
        """A setpoint went out to sysid (as its BLIMP_SETPOINT carries it: float32; HOLD
        applies neither): the own-motion model runs it from one uplink latency on."""
        if sysid in self.own_motion:
            held = mode == SetpointMode.HOLD
            self.own_motion[sysid].on_setpoint(t_s, 0.0 if held else torque_nm,
                                               0.0 if held else force_n)

    def set_latency(self, sysid: int, latency_s: float) -> bool:
        """The link latency the own-motion model takes each way (float32, as the tlog's
        "lat_" record keeps it). True when it changed. The prediction is made for sysid from
        when it reaches [gains] latency_compensation_min_s until it falls below 0.8 of it.
        A latency that is not a finite number of seconds >= 0 (a damaged record in a replay) is
        not taken: False, the one before stands."""
        value = float(np.float32(latency_s))
        if not is_latency(value):
            return False
        if self.latency_s.get(sysid, 0.0) == value:
            return False
        self.latency_s[sysid] = value
        g = self.cfg.gains
        if value >= g.latency_compensation_min_s:
            self._compensated.add(sysid)
        elif value < 0.8 * g.latency_compensation_min_s:
            self._compensated.discard(sysid)
        return True

    def compensates(self, sysid: int) -> bool:
        """Whether sysid's loops and tracks use the own-motion prediction now."""
        return self.cfg.gains.latency_compensation and sysid in self._compensated

    def _predicted(self, sysid: int, target: int, t_s: float) -> TrackEstimate | None:
        """sysid's track of target as the loops use it: predicted from the track's time to
        when this step's setpoint lands (one uplink latency on), through delay.OwnMotion
        ([gains] latency_compensation, where the latency calls for it: compensates; docs/
        groundstation.md "A lossy, slow radio")."""
        track = self.estimate(sysid, target, t_s)
        if track is None or not track.valid or not self.compensates(sysid):
            return track
        state_s = self.trackers[sysid].tracks[target].t_s
        latency = self.latency_s.get(sysid, 0.0)
        if state_s is None or t_s - state_s > PREDICT_FRAME_AGE_MAX_S:
            return track
        land_s = t_s + latency
        own = self.own_motion[sysid].motion(state_s, land_s, latency, latency, "loops")
        if own is None:
            return track
        h = land_s - state_s
        return replace(track,
                       distance_m=track.distance_m + track.range_rate_m_s * h - own.advance_m,
                       range_rate_m_s=track.range_rate_m_s - own.speed_change_m_s,
                       bearing_rad=track.bearing_rad + track.bearing_rate_rad_s * h
                       - own.turned_rad)

    def _target_force(self, sysid: int, target: int) -> float:
        """The forward force sysid's own adds ([formation] thrust_feed_forward): that fraction
        of the force the target was last sent, along sysid's nose (the cosine of their
        relative heading in this step's layout, where it has both observable, never below 0;
        else the whole force). 0 where the target was sent none."""
        k = self.cfg.formation.thrust_feed_forward
        st = self.status.get(target)
        if k == 0.0 or st is None or st.setpoint is None:
            return 0.0
        force = st.setpoint.force_x_n
        est = self._layout_now
        own = est.blimps.get(sysid) if est is not None else None
        other = est.blimps.get(target) if est is not None else None
        if own is not None and other is not None and own.observable and other.observable:
            force *= max(0.0, math.cos(other.heading_rad - own.heading_rad))
        return k * force

    def _handover(self, leader: int, command: OperatorCommand,
                  tel: Telemetry | None, t_s: float) -> OperatorCommand:
        """The automatic handover (formation.handover_yaw, handover_brake): while a switch is
        pending, the leader's yaw stick turns it toward where the layout places the new leader
        and its forward stick brakes the speed the layout gives it, unless the operator moves
        the forward or yaw stick (then the operator's command stands)."""
        f, new, est = self.cfg.formation, self.swarm.pending, self._layout_now
        if f.handover != "auto" or not new or est is None or tel is None:
            return command
        yaw = formation.handover_yaw(
            f, formation.sight_line(est.blimps.get(leader), est.blimps.get(new),
                                    self.ahead[leader]), tel.yaw_rate_rad_s)
        if yaw is None:
            return command
        self.handover_turning = True          # it turns the leader unless the operator flies
        if (abs(command.forward) > formation.OVERRIDE_STICK
                or abs(command.yaw) > formation.OVERRIDE_STICK):
            return command
        self.status[leader].slot_mode = "handover"
        brake = formation.handover_brake(
            f, self._layout_call(self.layout.forward_speed, leader, t_s))
        return replace(command, yaw=yaw, forward=brake if brake < 0.0 else command.forward)

    def slot_for(self, sysid: int, target: int, t_s: float) -> formation.Slot:
        """This follower's slot among whoever follows target (formation.shape_slots); the
        assignment is brought up to date once per target and time (_assign_slots)."""
        if self._assigned_at.get(target) != t_s:
            self._assign_slots(target, t_s)
        return self._shape[target][self.slots[target].get(sysid, 0)]

    def _assign_slots(self, target: int, t_s: float) -> None:
        """formation.assign_slots for target's followers: afresh when the leader or its
        followers change, and each second where the layout places them, taken only when it
        cuts the summed distance to the slots by over REASSIGN_GAIN_M (no flapping).
        Places are the layout's, in the leader's frame: for the leader's followers only."""
        self._assigned_at[target] = t_s
        mates = tuple(s for s in self.cfg.order if s != target and self.swarm.follows(s) == target)
        ahead = self.ahead[mates[0]] if mates else 0.0
        waiting = target == self.swarm.leader and self.tree_active and self._tree_planned
        if waiting:
            slots = formation.tree_leader_slots(self.cfg.formation, len(mates), ahead)
        else:
            slots = formation.shape_slots(self.cfg.formation, len(mates))
        self._shape[target] = slots
        est = self._layout_now
        places = {}
        if est is not None and target == self.swarm.leader:
            places = {s: (est.blimps[s].x_m, est.blimps[s].y_m) for s in mates
                      if s in est.blimps and est.blimps[s].observable}
        key = (self.swarm.leader, mates, waiting)
        if self._slot_key.get(target) != key:
            self._slot_key[target] = key
            self.slots[target] = formation.assign_slots(slots, mates, ahead, places)
            self._next_assign_s[target] = t_s + REASSIGN_EVERY_S
        elif len(places) >= 2 and t_s >= self._next_assign_s.get(target, 0.0):
            self._next_assign_s[target] = t_s + REASSIGN_EVERY_S
            now = self.slots[target]
            new = formation.assign_slots(slots, mates, ahead, places)
            if (formation.assignment_cost(now, slots, ahead, places)
                    - formation.assignment_cost(new, slots, ahead, places) > REASSIGN_GAIN_M):
                self.slots[target] = new

    def slot_bearing(self, sysid: int, target: int) -> float:
        """psi_setpoint of eq (8) at this follower's slot, before slot keeping."""
        return self.slot_for(sysid, target, self.now_s).bearing_rad

    def _note_alerts(self, t_s: float) -> None:
        """Events for the pipeline's own alerts (the swarm emits its own): raised when one
        appears, cleared when it is gone."""
        now = {(a.kind, a.sysid): a for a in self._own_alerts(t_s)}
        for key, alert in now.items():
            if key not in self._own_alert_keys:
                self.events.emit(AlertRaised(t_s, alert.sysid, alert.kind, alert.text))
        for key, alert in self._own_alert_keys.items():
            if key not in now:
                self.events.emit(AlertCleared(t_s, alert.sysid, alert.kind, alert.text))
        self._own_alert_keys = now

    # -- views ---------------------------------------------------------------------------------

    def alerts(self, t_s: float) -> list[Alert]:
        """The swarm's alerts plus the pipeline's own (_own_alerts)."""
        return self.swarm.alerts() + self._own_alerts(t_s)

    def _own_alerts(self, t_s: float) -> list[Alert]:
        """A blimp of another dialect, a lost camera (no frame for CAMERA_LOST_S: its blimp
        cannot see, so it searches), a frozen one (the same image for over CAMERA_FROZEN_S:
        it searches too), a lost link (no telemetry for LINK_LOST_S) and a controller that
        raised (the blimp holds)."""
        out = []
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
            if st.controller_error is not None:
                out.append(Alert(AlertKind.CONTROLLER_ERROR, sysid,
                                 f"blimp {sysid}: controller error ({st.controller_error}): "
                                 f"holding", t_s))
        return out

    def operator_view(self, t_s: float, poses: dict[int, Pose] | None = None) -> OperatorView:
        return OperatorView(t_s, self.cfg.order, self.swarm.leader, poses or {},
                            tuple(self.alerts(t_s)), self.swarm.pending,
                            follows=self.swarm.following,
                            auto_handover=self.cfg.formation.handover == "auto",
                            handover_turning=self.handover_turning)

    def role_message_fields(self, time_ms: int) -> dict:
        return self.swarm.role_message(time_ms)


# ---------------------------------------------------------------------------------------------
# I/O: cameras, session log, the asyncio loop

def camera_source(text: str) -> int | str:
    return int(text) if text.strip().isdigit() else text


class CameraReader(threading.Thread):
    """Reads one camera in its own thread (cv2.VideoCapture, FFMPEG for URLs and files) and
    keeps only the newest frame. A dead or missing camera is retried every retry_s; the event
    loop only ever looks at `latest()` and never waits on it. With a `recorder`
    (recording.VideoRecorder) a URL or file source is read raw: FFMPEG hands over each received
    JPEG, which is recorded as it came and decoded here with cv2.imdecode (what a replay
    decodes too, so the pixels are the same); a stream that is not MJPEG is read decoded and
    not recorded (`record_error` says so)."""

    def __init__(self, source: str, retry_s: float = 2.0, timeout_ms: int = 3000,
                 clock: Callable[[], float] = time.monotonic, recorder: Any = None,
                 observer: int = 0):
        super().__init__(daemon=True, name=f"camera {source}")
        self.clock = clock                 # capture times in the ground station's clock
        # a dead camera is an alert (Pipeline.alerts), not a line on stderr every retry
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        cv2.setLogLevel(2)  # errors only (OpenCV log levels: 0 silent .. 6 verbose)
        self.source = camera_source(source)
        self.retry_s = retry_s
        self.timeout_ms = timeout_ms
        self._lock = threading.Lock()
        self._latest: tuple[int, float, np.ndarray] | None = None
        self._stopping = threading.Event()
        self.seq = 0
        self.opened = False
        self.failures = 0
        self.recorder = recorder
        self.observer = observer
        self.record_error: str | None = (
            "a local camera device is not recorded (its frames are not JPEG)"
            if recorder is not None and isinstance(self.source, int) else None)

    def _open(self) -> cv2.VideoCapture:
        if isinstance(self.source, int):
            return cv2.VideoCapture(self.source)
        cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG,
                               [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, self.timeout_ms,
                                cv2.CAP_PROP_READ_TIMEOUT_MSEC, self.timeout_ms])
        if self._raw() and cap.isOpened():
            cap.set(cv2.CAP_PROP_FORMAT, -1)    # the received packets, not decoded
        return cap

    def _raw(self) -> bool:
        return self.recorder is not None and self.record_error is None

    def _frame(self, data: np.ndarray, captured: float) -> np.ndarray | None:
        """A read's frame; in raw mode the packet is a JPEG, recorded, then decoded. None: the
        stream is not MJPEG (raw mode is then given up for good)."""
        if not self._raw():
            return data
        jpeg = data.tobytes()
        if not jpeg.startswith(JPEG_SOI):
            self.record_error = "the camera's stream is not MJPEG: its video is not recorded"
            return None
        frame = cv2.imdecode(data.reshape(-1), cv2.IMREAD_COLOR)
        if frame is not None:
            self.recorder.write(self.observer, self.seq + 1, captured, jpeg)
        return frame

    def run(self) -> None:
        while not self._stopping.is_set():
            cap = self._open()
            self.opened = cap.isOpened()
            if not self.opened:
                self.failures += 1
                cap.release()
                self._stopping.wait(self.retry_s)
                continue
            pace = 0.0
            if isinstance(self.source, str) and Path(self.source).is_file():
                fps = cap.get(cv2.CAP_PROP_FPS)
                pace = 1.0 / fps if fps and fps > 0 else 1.0 / 30
            raw = self._raw()
            while not self._stopping.is_set():
                ok, data = cap.read()
                if not ok or data is None:
                    break
                captured = self.clock()
                frame = self._frame(data, captured)
                if frame is None:
                    if raw and not self._raw():     # not MJPEG: read it decoded instead
                        break
                    continue                        # a JPEG that does not decode: skipped
                with self._lock:
                    self.seq += 1
                    self._latest = (self.seq, captured, frame)
                if pace:
                    self._stopping.wait(pace)
            cap.release()
            self.opened = False
            if raw and not self._raw():
                continue                            # reopen at once, decoded
            self.failures += 1
            self._stopping.wait(self.retry_s)

    def latest(self) -> tuple[int, float, np.ndarray] | None:
        with self._lock:
            return self._latest

    def stop(self) -> None:
        self._stopping.set()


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
        self.tlog_bytes = self.tlog_path.stat().st_size   # where the next record will start
        self._frames = (open(self.frames_path, "a", encoding="utf-8")  # noqa: SIM115
                        if self.frames_path else None)

    def packet(self, data: bytes, unix_s: float | None = None,
               stamp_us: int | None = None) -> None:
        """One record: stamped with unix_s (default: now), or exactly stamp_us [us]."""
        stamp = stamp_us if stamp_us is not None else int(
            (time.time() if unix_s is None else unix_s) * 1e6)
        record = memoryview(struct.pack(">Q", stamp) + bytes(data))
        self.tlog_bytes += len(record)
        while record:                  # a regular file takes it whole; loop on a short write
            record = record[self._tlog.write(record):]

    def frame(self, observer: int, seq: int, t_s: float, captured_s: float,
              detections: list[Detection]) -> None:
        """One processed frame. `tlog_bytes` is the tlog's length when it was processed: the
        records before that offset reached the pipeline before this frame (replay's order)."""
        line = {"observer": observer, "seq": seq, "t_s": round(t_s, 6),
                "captured_s": round(captured_s, 6), "unix_s": round(time.time(), 6),
                "tlog_bytes": self.tlog_bytes,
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
# fm_<k>: a follower's formation mode (formation.SlotCommand.mode) as a number
FORMATION_MODE_CODE = {"fallback": 0, "slot": 1, "separating": 2, "holding": 3, "pre-turn": 4}
LAYOUT_NOT_PLACED, LAYOUT_PLACED, LAYOUT_OBSERVABLE = 0, 1, 2   # lo_<k>


class EstimateRecorder:
    """What the pipeline estimated at one control step, as log-only MAVLink records (written to
    the session log, never sent to a blimp), system gcs_sysid, component MAV_COMP_ID_LOG,
    time_boot_ms = session time (docs/mavlink-tools.md "Flight logs"):
    - NAMED_VALUE_INT "leader" (the leader's sysid, 0 for none);
    - for every blimp that follows or searches for another: NAMED_VALUE_INT "v_<obs>_<tgt>" (1:
      its camera track of tgt is valid, 0: not) and, while it has a track at all,
      NAMED_VALUE_FLOAT "d_<obs>_<tgt>" [m] and "psi_<obs>_<tgt>" [rad] (eqs 1-3);
    - the step's swarm layout (layout.py, Pipeline.layout_now: the estimate the formation used,
      not made again), for every blimp in it, the leader included: NAMED_VALUE_FLOAT "lx_<k>",
      "ly_<k>" [m] (ahead of the leader's nose, to its right) and "lh_<k>" [rad] (heading
      relative to the leader's), NAMED_VALUE_INT "lo_<k>" (0 not placed, 1 placed, 2
      observable); none at a step where the layout failed;
    - for every follower flying to its formation slot (BlimpStatus.slot_mode set: following
      with a valid track): NAMED_VALUE_INT "fm_<k>" (0 fallback, 1 slot, 2 separating, 3 holding,
      4 pre-turn);
    - while a switch is pending (the switch timeline: requested at the first, switched at the
      step "leader" changes): NAMED_VALUE_INT "pending" (the asked-for leader) and "handover"
      (1: the automatic handover placed the new leader and turns the old one, 0: not).
    And, not per step: NAMED_VALUE_FLOAT "lat_<k>" [s] whenever the link latency the
    own-motion model takes for blimp k changes (Pipeline.set_latency; a replay needs it).
    A name over 10 characters is not written: v_/d_/psi_ for sysids above 99 (psi_100_1);
    the layout's and the mode's names fit every sysid (lx_255)."""

    def __init__(self, dialect: Any, gcs_sysid: int):
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=gcs_sysid, srcComponent=MAV_COMP_ID_LOG)
        self._names: dict[int, tuple[bytes, ...] | None] = {}   # sysid -> lx, ly, lh, lo, fm

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def _layout_names(self, sysid: int) -> tuple[bytes, ...] | None:
        names = self._names.get(sysid, ())
        if names == ():
            names = tuple(f"{p}_{sysid}".encode() for p in ("lx", "ly", "lh", "lo", "fm"))
            names = self._names[sysid] = (names if max(map(len, names)) <= RECORD_NAME_LEN
                                          else None)
        return names

    def latency_record(self, sysid: int, latency_s: float, time_ms: int) -> bytes:
        """The packed "lat_<k>" record of blimp k's link latency."""
        return self.pack(self.dialect.MAVLink_named_value_float_message(
            time_ms & 0xFFFFFFFF, f"lat_{sysid}".encode(), latency_s))

    def layout_records(self, layout: LayoutEstimate | None, time_ms: int) -> list:
        """The lx/ly/lh/lo records (unpacked messages) of one layout estimate."""
        d, ms = self.dialect, time_ms & 0xFFFFFFFF
        f32, i32 = d.MAVLink_named_value_float_message, d.MAVLink_named_value_int_message
        out = []
        for s, b in (layout.blimps.items() if layout is not None else ()):
            names = self._layout_names(s)
            if names is None:
                continue
            place = (LAYOUT_OBSERVABLE if b.observable else
                     LAYOUT_PLACED if b.placed else LAYOUT_NOT_PLACED)
            out += [f32(ms, names[0], b.x_m), f32(ms, names[1], b.y_m),
                    f32(ms, names[2], b.heading_rad), i32(ms, names[3], place)]
        return out

    def track_records(self, est: TrackEstimate | None, obs: int, tgt: int,
                      time_ms: int) -> list:
        """The v/d/psi records (unpacked messages) of obs's track of tgt."""
        d, ms = self.dialect, time_ms & 0xFFFFFFFF
        f32, i32 = d.MAVLink_named_value_float_message, d.MAVLink_named_value_int_message
        out = [i32(ms, f"v_{obs}_{tgt}".encode(), int(est is not None and est.valid))]
        if est is not None:
            out += [f32(ms, f"d_{obs}_{tgt}".encode(), est.distance_m),
                    f32(ms, f"psi_{obs}_{tgt}".encode(), est.bearing_rad)]
        return out

    def packets(self, pipeline: Pipeline, t_s: float, time_ms: int) -> list[bytes]:
        swarm, ms = pipeline.swarm, time_ms & 0xFFFFFFFF
        i32 = self.dialect.MAVLink_named_value_int_message
        out = [self.pack(i32(ms, b"leader", swarm.leader))]
        if swarm.pending:
            out += [self.pack(i32(ms, b"pending", swarm.pending)),
                    self.pack(i32(ms, b"handover", int(pipeline.handover_turning)))]
        for obs in pipeline.cfg.order:
            tgt = swarm.follows(obs)
            if tgt == 0 or len(f"psi_{obs}_{tgt}") > RECORD_NAME_LEN:
                continue
            out += [self.pack(msg) for msg in
                    self.track_records(pipeline.estimate(obs, tgt, t_s), obs, tgt, ms)]
        out += [self.pack(msg) for msg in self.layout_records(pipeline.layout_now(t_s), ms)]
        for s in pipeline.cfg.order:
            mode = pipeline.status[s].slot_mode
            names = self._layout_names(s)
            # a follower's mode only: the leader's "handover" (the automatic turn) has no
            # record yet (docs/mavlink-tools.md)
            if mode in FORMATION_MODE_CODE and names is not None:
                out.append(self.pack(i32(ms, names[4], FORMATION_MODE_CODE[mode])))
        return out


# The schedule (DESIGN.md contract 9): GroundStation.tick(now) is the whole per-step schedule;
# the asyncio runner (run), the lockstep simulation (sitl/lockstep.py) and the tests call it.
TICK_S = 0.004              # the asyncio runner calls tick() this often
ROLES_PERIOD_S = 0.5        # BLIMP_SWARM_ROLE to every blimp
HEARTBEAT_PERIOD_S = 1.0    # HEARTBEAT, latency probe, version request, auto-arm, log flush
FORCE_DISARM = 21196.0      # MAVLink's "force" magic for param2 of COMPONENT_ARM_DISARM
ESTOP_REPEATS_S = (0.0, 0.05, 0.15, 0.4)   # every e-stop disarm is sent again (UDP may drop one)

MessageHandler = Callable[[int, Any, float], None]   # (sysid, pymavlink message, now)


class GroundStation:
    """The running ground station: links, cameras, the pipeline and the session log, stepped by
    `tick(now)`, the whole schedule in one function (DESIGN.md contract 9): links (reopened when
    lost, polled, messages dispatched through one table), camera frames, and at the control rate
    the operator, the pipeline, setpoints, roles (2 Hz), and each second heartbeats, the latency
    probe, version requests and auto-arming. `run()` calls it from asyncio; the lockstep
    simulation calls it with the World's time. `operator` is any OperatorSource (ManualInput,
    what the UI and a keyboard feed, by default); `operator_sees()` is what the operator sees of
    the room (in simulation the ground truth; the control path never reads it)."""

    def __init__(self, cfg: SwarmConfig, operator: OperatorSource | None = None,
                 log_dir: str | Path | None = None, links: dict | None = None,
                 cameras: dict | None = None, clock: Callable[[], float] = time.monotonic,
                 arm: bool = False, log: SessionLog | None = None,
                 log_clock: Callable[[], float] | None = None, console: bool = True,
                 operator_sees: Callable[[], dict[int, Pose]] | None = None,
                 strict: bool | None = None, video: bool = True,
                 video_max_bytes: int = DEFAULT_VIDEO_MAX_BYTES,
                 session_info: dict | None = None, detect_workers: int = 0):
        from groundstation.link import Link  # pymavlink import kept out of Pipeline users

        self.cfg = cfg
        self.pipeline = Pipeline(cfg, strict=strict)
        self.operator = operator or ManualInput()
        self.clock = clock
        self.t0 = clock()
        self.t0_unix = time.time()         # the session's start on the wall clock
        self._tick_now = 0.0               # the time of the tick under way (or the last one)
        self._tick_stamp_us: int | None = None   # ... and its tlog stamp, where ticks take it
        self.log = log if log is not None else (SessionLog(log_dir) if log_dir is not None
                                                else None)
        # Unix seconds for log stamps; None: the session's start on the wall clock plus the
        # time of the tick that logs it (replay reads the session time back from a stamp)
        self.log_clock = log_clock
        # the cameras' received JPEGs beside the tlog (recording.py), when this station makes
        # its cameras and keeps a log: `blimp-gs fly` (--no-video: none)
        self.video = (VideoRecorder(self.log.folder / "video", self.t0, video_max_bytes)
                      if video and self.log is not None and cameras is None
                      and self.log.frames_path is not None else None)
        if self.log is not None and self.log.frames_path is not None:
            info = {"t0_unix": self.t0_unix, "source": cfg.source,
                    "blimps": list(cfg.order), "video": self.video is not None,
                    **(session_info or {})}
            (self.log.folder / SESSION_INFO).write_text(json.dumps(info, indent=1) + "\n")
        self.console = console             # notices also go to stderr
        self.operator_sees = operator_sees or dict
        self.estimates = (EstimateRecorder(mavlink_dialect.load(), cfg.gcs_sysid)
                          if self.log else None)
        on_bytes = self._log_packet if self.log else None
        self.links = links if links is not None else {
            b.sysid: Link(b.mavlink_url, b.sysid, cfg.gcs_sysid, cfg.signing_key,
                          on_bytes=on_bytes) for b in cfg.blimps}
        for link in self.links.values():
            if link.on_bytes is None:
                link.on_bytes = on_bytes
        self.cameras = cameras if cameras is not None else {
            b.sysid: CameraReader(b.camera, clock=clock, recorder=self.video, observer=b.sysid)
            for b in cfg.blimps}
        self._frame_seq: dict[int, int] = {}
        # detection off the event loop (issue 17): `detect_workers` threads run each camera's
        # detector (one frame in detection per camera; OpenCV releases the GIL in its work), the
        # tracks and layout take the result in the loop's thread; 0: detect inline (lockstep)
        self._workers = (ThreadPoolExecutor(detect_workers, thread_name_prefix="detect")
                         if detect_workers > 0 else None)
        self._detecting: dict[int, tuple] | None = {} if self._workers is not None else None
        self._setpoint_seq = {b.sysid: 0 for b in cfg.blimps}
        self._opening: set[int] = set()
        self._link_said: dict[int, str | None] = {}  # the link trouble last told (note_link)
        self.rearm: dict[int, tuple[float, float]] = {}  # rebooted blimp -> (since, last try)
        self.notices: list[str] = []       # what notify() told the operator, with times
        # connect-time compatibility check (docs/dialect.md): sysid -> None (dialect matches)
        # or the mismatch text; a blimp not known to match is never sent a setpoint or an arm
        self.compat: dict[int, str | None] = {}
        self.stats = LoopStats()
        self.stop_event = asyncio.Event()
        # `--arm`: each blimp is armed when its dialect check passes and again each second for
        # ARM_WINDOW_S until it reports armed; the operator's disarm sets this to -inf
        self.arm_until_s = math.inf if arm else -1.0
        self.checked_s: dict[int, float] = {}   # sysid -> when its dialect check first passed
        self.arm_asked_until_s: dict[int, float] = {}   # the operator's arms still repeated
        self.control_period_s = 1.0 / cfg.formation.control_rate_hz
        self._next_control_s = 0.0
        self._next_roles_s = 0.0
        self._next_heartbeat_s = 0.0
        self._estop_due: list[float] = []
        self._loop: asyncio.AbstractEventLoop | None = None   # set while run() runs
        # the one dispatch table on message type: what the station itself needs; subscribe()
        # adds more (the UI: battery, heartbeats, status texts, command acks)
        self._handlers: dict[str, list[MessageHandler]] = {
            "BLIMP_STATE": [self._on_state], "AUTOPILOT_VERSION": [self._on_version]}
        # after each control step: hook(now, setpoints) (the lockstep simulation samples there)
        self.control_hooks: list[Callable[[float, dict[int, Setpoint]], None]] = []

    def now(self) -> float:
        return self.clock() - self.t0

    def subscribe(self, msg_type: str, handler: MessageHandler) -> None:
        """Call handler(sysid, msg, now) for every message of this type (pymavlink's name, e.g.
        "SYS_STATUS") that blimp sysid sends about itself."""
        self._handlers.setdefault(msg_type, []).append(handler)

    # -- the schedule ------------------------------------------------------------------------

    def tick(self, now: float | None = None) -> None:
        """One step of the whole schedule at session time `now` (default: now())."""
        now = self.now() if now is None else now
        self._tick_stamp_us = None
        if self.log is not None and self.log_clock is None:
            # the tlog stamps this tick's records in whole microseconds of the wall clock: the
            # tick runs at exactly that stamp's session time, so that a replay, which knows
            # only the stamps, gives the layout and the loops the times this tick gave them
            # (a time a microsecond off flipped a threshold now and then: the replay's layout
            # 1.8e-4 m off)
            self._tick_stamp_us = int((self.t0_unix + now) * 1e6)
            now = self._tick_stamp_us * 1e-6 - self.t0_unix
        self._tick_now = now
        for sysid, link in self.links.items():
            if sysid not in self._opening and link.needs_reopen(now):
                self._reopen(sysid, link, now)
            for msg in link.poll(now):
                self.on_message(sysid, msg, now)
            self.note_link(sysid, link)
            latency = getattr(getattr(link, "stats", None), "latency_s", None)
            if (self.pipeline.set_latency(sysid, latency if latency is not None else 0.0)
                    and self.estimates is not None):
                self._log_packet(self.estimates.latency_record(
                    sysid, self.pipeline.latency_s[sysid], _ms(now)))
        for sysid, cam in self.cameras.items():
            if self._detecting is not None and not self._detected(sysid, now):
                continue                        # its last frame is still being detected
            got = cam.latest()
            if got is None or got[0] == self._frame_seq.get(sysid):
                continue
            seq, captured, frame = got
            self._frame_seq[sysid] = seq
            if self._detecting is not None and isinstance(frame, np.ndarray) and frame.ndim == 3:
                self._detecting[sysid] = (self._workers.submit(self.pipeline.detect, sysid, frame),
                                          seq, captured - self.t0, frame)
            else:
                self.process_frame(sysid, seq, frame, captured - self.t0, now)
        while self._estop_due and now >= self._estop_due[0]:
            self._estop_due.pop(0)
            self._disarm_all(force=True)
        if now + 1e-9 >= self._next_control_s:
            self._next_control_s += self.control_period_s
            if self._next_control_s < now:      # fell behind (a stalled real-time loop)
                self._next_control_s = now + self.control_period_s
            self._control_step(now)

    def _control_step(self, now: float) -> None:
        out = self.operator.poll(self.pipeline.operator_view(now, self.operator_sees()))
        self._operator_actions(out, now)
        setpoints = self.pipeline.step(now, out)
        for sysid, sp in setpoints.items():
            self.send_setpoint(sysid, sp, now)
        if now >= self._next_roles_s:
            self.send_roles(now)
            self._next_roles_s = now + ROLES_PERIOD_S
        if now >= self._next_heartbeat_s:
            for sysid, link in self.links.items():
                if sysid not in self.compat:
                    self.request_version(sysid)
                link.send_heartbeat()
                link.send_ping(now)
                if self.auto_arm_due(sysid, now) or self.asked_arm_due(sysid, now):
                    self.send_arm(sysid, True)
            self._next_heartbeat_s = now + HEARTBEAT_PERIOD_S
            if self.log:
                self.log.flush()
            if self.video is not None:
                self.video.flush()
        if self.estimates is not None:     # every control step: leader, eqs 1-3, layout, modes
            for packet in self.estimates.packets(self.pipeline, now, _ms(now)):
                self._log_packet(packet)
        self.stats.control_steps += 1
        for hook in self.control_hooks:
            hook(now, setpoints)

    def _operator_actions(self, out: OperatorOutput, now: float) -> None:
        """What the operator asked of the links: arm/disarm, the emergency stop."""
        for sysid, arm, force in out.arm:
            if not arm:
                self.arm_until_s = -math.inf     # a disarm ends `--arm`'s re-arming
            targets = self.cfg.order if sysid == 0 else (sysid,) if sysid in self.links else ()
            for s in targets:
                self.send_arm(s, arm, force)
                # an arm is sent again each second until the blimp reports armed, for
                # ARM_WINDOW_S (a radio drops a datagram now and then); a disarm ends it
                if arm:
                    self.arm_asked_until_s[s] = now + ARM_WINDOW_S
                else:
                    self.arm_asked_until_s.pop(s, None)
        if out.estop:
            self.arm_until_s = -math.inf
            self.arm_asked_until_s.clear()
            self.notify("EMERGENCY STOP: disarming every blimp")
            self._estop_due = [now + at for at in ESTOP_REPEATS_S[1:]]
            self._disarm_all(force=True)

    def _disarm_all(self, force: bool) -> None:
        for sysid in self.cfg.order:
            self.send_arm(sysid, False, force)

    def _reopen(self, sysid: int, link, now: float) -> None:
        """Open a link again: in a thread while run() runs (a serial open or TCP connect may
        block), else at once. A failure is told (note_link) and retried after the link's
        retry_s. Link.open counts reconnections."""
        if self._loop is not None:
            self._opening.add(sysid)
            self._loop.create_task(self._reopen_async(sysid, link, now))
            return
        try:
            link.open(now)
        except Exception:  # noqa: BLE001 - a dead link is retried, never fatal
            link.stats.connected = False
        self.note_link(sysid, link)

    async def _reopen_async(self, sysid: int, link, now: float) -> None:
        try:
            await asyncio.to_thread(link.open, now)
        except Exception:  # noqa: BLE001 - a dead link is retried, never fatal
            link.stats.connected = False
        finally:
            self._opening.discard(sysid)
            self.note_link(sysid, link)

    # -- messages ------------------------------------------------------------------------------

    def on_message(self, sysid: int, msg: Any, now: float) -> None:
        """One received message, dispatched by type (the one string comparison, at the edge)
        when blimp sysid sent it about itself; a malformed one is counted, never raised."""
        self.stats.messages += 1
        try:
            if msg.get_srcSystem() != sysid:
                return
            for handler in self._handlers.get(msg.get_type(), ()):
                handler(sysid, msg, now)
        except (AttributeError, TypeError, ValueError):
            self.stats.bad_messages += 1

    def _on_state(self, sysid: int, msg: Any, now: float) -> None:
        tel = telemetry_from_state(msg, now)
        st = self.pipeline.status.get(sysid)
        was_armed = bool(st and st.telemetry and st.telemetry.armed)
        if self.pipeline.on_telemetry(sysid, tel):
            self._rebooted(sysid, was_armed, now)
        if sysid in self.rearm:
            self._rearm_step(sysid, tel, now)

    def _on_version(self, sysid: int, msg: Any, now: float) -> None:
        was_refused = self.refused(sysid)
        if self.check_version(sysid, msg) is None and was_refused \
                and sysid not in self.checked_s and sysid not in self.rearm:
            self.checked_s[sysid] = now
            if now <= self.arm_until_s:          # `--arm`: arm it now (and each second)
                self.send_arm(sysid, True)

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

    # -- the operator's console ------------------------------------------------------------------

    def notify(self, text: str) -> None:
        """A line for the operator: self.notices and, with `console`, stderr (the console of
        `blimp-gs fly`)."""
        self.notices.append(f"{self.now():.2f} {text}")
        if self.console:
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

    # -- reboots and arming ----------------------------------------------------------------------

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

    def asked_arm_due(self, sysid: int, now: float) -> bool:
        """Whether to send the operator's arm of blimp sysid again (once a second): it was
        asked at most ARM_WINDOW_S ago and the blimp does not report armed."""
        until = self.arm_asked_until_s.get(sysid)
        if until is None:
            return False
        tel = self.pipeline.status[sysid].telemetry if sysid in self.pipeline.status else None
        if now > until or (tel is not None and tel.armed):
            del self.arm_asked_until_s[sysid]
            return False
        return True

    # -- sending ---------------------------------------------------------------------------------

    def send_setpoint(self, sysid: int, sp: Setpoint, now: float) -> None:
        link = self.links.get(sysid)
        if link is None or self.refused(sysid):
            return
        d = link.dialect
        self._setpoint_seq[sysid] = (self._setpoint_seq[sysid] + 1) & 0xFFFF
        msg = d.MAVLink_blimp_setpoint_message(
            int(now * 1000) & 0xFFFFFFFF, sysid, 1, int(sp.mode), sp.force_x_n, sp.force_z_n,
            sp.torque_z_nm, sp.pitch_rad, sp.height_m, self._setpoint_seq[sysid])
        link.send(msg)
        self.pipeline.on_setpoint_sent(sysid, now, int(sp.mode), float(np.float32(sp.torque_z_nm)),
                                       float(np.float32(sp.force_x_n)))

    def send_arm(self, sysid: int, arm: bool, force: bool = False) -> None:
        """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM to one blimp (an arm only once it passed
        the dialect check; `force` a disarm even in flight)."""
        link = self.links.get(sysid)
        if link is not None and not (arm and self.refused(sysid)):
            link.send(link.dialect.MAVLink_command_long_message(
                sysid, 1, link.dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0,
                FORCE_DISARM if force and not arm else 0.0, 0, 0, 0, 0, 0))

    def send_roles(self, now: float) -> None:
        fields_ = self.pipeline.role_message_fields(int(now * 1000))
        for link in self.links.values():
            link.send(link.dialect.MAVLink_blimp_swarm_role_message(**fields_))

    def _log_packet(self, data: bytes) -> None:
        if self.log is not None:
            if self._tick_stamp_us is not None:
                self.log.packet(data, stamp_us=self._tick_stamp_us)
            else:
                self.log.packet(data, self.log_clock() if self.log_clock is not None
                                else self.t0_unix + self._tick_now)

    # -- frames ----------------------------------------------------------------------------------

    def _detected(self, sysid: int, now: float) -> bool:
        """With detection workers: True when sysid's camera has no frame in detection (its
        finished one, if any, is taken into the pipeline now, in this thread)."""
        job = self._detecting.get(sysid)
        if job is None:
            return True
        future, seq, captured_s, frame = job
        if not future.done():
            return False
        del self._detecting[sysid]
        try:
            detected = future.result()
        except Exception:  # noqa: BLE001 - a detector bug: counted like any frame's
            self.stats.errors += 1
            if self.pipeline.strict:
                raise
            return True
        self.process_frame(sysid, seq, frame, captured_s, now, detected)
        return True

    def process_frame(self, sysid: int, seq: int, frame: Any, captured_s: float,
                      now: float | None = None, detected: list | None = None) -> None:
        """One frame (captured at session time captured_s; None: the camera gave none) through
        the pipeline; nothing a frame contains can raise out of here (a pipeline bug is counted,
        and raised where the pipeline is strict). `detected`: its detections, made by a
        detection worker (Pipeline.on_frame)."""
        t = self.now() if now is None else now
        try:
            if frame is not None and not (isinstance(frame, np.ndarray) and frame.ndim == 3):
                self.stats.bad_frames += 1
                frame = None
            dets = self.pipeline.on_frame(sysid, captured_s, frame, detected)
            self.stats.frames += 1
            if self.log:
                self.log.frame(sysid, seq, t, captured_s, dets)
        except Exception:
            self.stats.errors += 1
            if self.pipeline.strict:
                raise

    # -- run -------------------------------------------------------------------------------------

    async def _schedule_task(self) -> None:
        while not self.stop_event.is_set():
            try:
                self.tick()
            except Exception:  # noqa: BLE001 - keep flying on a bug in one step
                self.stats.errors += 1
                if self.pipeline.strict:
                    raise
            await asyncio.sleep(TICK_S)

    async def run(self, duration_s: float | None = None) -> LoopStats:
        """Fly until stop_event (Ctrl-C / SIGTERM in the main thread) or duration_s; then send
        HOLD to every blimp, stop the cameras and close the log."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, self.stop_event.set)
                except (NotImplementedError, RuntimeError):
                    pass
        for cam in self.cameras.values():
            if isinstance(cam, threading.Thread) and not cam.is_alive():
                cam.start()
        task = asyncio.create_task(self._schedule_task())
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
            await asyncio.gather(task, return_exceptions=True)
            self._loop = None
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
        for cam in self.cameras.values():     # out of OpenCV before the interpreter exits
            if isinstance(cam, threading.Thread) and cam.is_alive():
                cam.join(timeout=CAMERA_JOIN_S)
        if self._workers is not None:
            self._workers.shutdown(wait=True, cancel_futures=True)
        for link in self.links.values():
            link.close()
        if self.video is not None:
            self.video.close()
        if self.log:
            self.log.close()


def _ms(now: float) -> int:
    """Session time in whole milliseconds (through whole microseconds, so a lockstep time of
    k us gives k // 1000 exactly)."""
    return int(round(now * 1e6)) // 1000
