"""The paper's experiment (Table I, Figs. 7-8) as seeded lockstep trials: three blimps in a random
initial formation fly a course with two consecutive sharp turns at waypoints j and j+1 to a goal;
the leader is flown by the scripted pilot, the followers by camera alone (real firmware in the
loop through sitl.world.World, the real GroundStation's schedule through sitl/lockstep.py).
Two conditions: the paper's leader switch at the turns, and none. docs/experiment.md.
"""

from __future__ import annotations

import argparse
import csv
import inspect
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from blimpspec import truth as truth_format
from sitl import metrics
from sitl.log import TruthLog
from sitl.params import ROOM_PRESETS, room_preset

TURNS = ("RR", "LL", "RL", "LR")   # direction of the turn at waypoint j, then at j+1
START_HOLD_S = 15.0                # the pilot waits this long for the formation to form
SETTLE_S = 8.0                     # the trial goes on this long after the leader reaches the goal
MARGIN_M = 0.9                     # the course (and the formation behind its start) keeps this
BEHIND_M = 2.6                     # room behind the start for the initial formation


@dataclass(frozen=True)
class Variant:
    """What a campaign varies beyond the paper's one course (the defaults are the paper's)."""
    turn_deg: float = 90.0          # each of the two turns
    turns: str = "RR"               # RR, LL (same way twice, a U), RL, LR (a zigzag)
    followers: int = 2              # the paper: three blimps
    hfov_deg: float = 70.0          # the follower cameras' horizontal field of view
    radio: str = "wifi"             # sitl.params.RADIO_PRESETS
    livery: str = "tinted"          # band: colour band only (hidden near the nose/tail axis)
    legs_m: tuple[float, float, float] = (5.0, 3.5, 3.5)  # start -> j, j -> j+1, j+1 -> goal
    cruise: float = 0.35            # the pilot's forward stick on a straight leg
    reaction_delay_s: float = 0.4
    stick_rate_per_s: float = 2.0
    # the pilot gives no forward stick beyond this heading error (PilotParams default 0.8 rad:
    # it turns nearly in place at a 90 deg waypoint); larger keeps speed through the turn
    turn_slowdown_rad: float = 0.8
    arrive_radius_m: float = metrics.ARRIVE_RADIUS_M   # the pilot's "at the waypoint" (0.6 m)
    time_limit_s: float = 150.0
    room: str = "lab"               # sitl.params.ROOM_PRESETS: the course is centred in it
    # the automatic handover's brake (Formation.handover_brake_per_m_s; 0: off, the default)
    handover_brake_per_m_s: float = 0.0
    # the automatic handover's yaw torque at full stick (Formation.handover_torque_nm; 0: the
    # swarm's default, 0.018 N.m, the airframe's whole differential thrust)
    handover_torque_nm: float = 0.0

    def label(self) -> str:
        return (f"turn {self.turn_deg:g} deg {self.turns}, {self.followers} followers, "
                f"hfov {self.hfov_deg:g} deg, radio {self.radio}, livery {self.livery}"
                + ("" if self.room == "lab" else f", room {self.room}")
                + (f", handover brake {self.handover_brake_per_m_s:g}"
                   if self.handover_brake_per_m_s else "")
                + (f", handover torque {self.handover_torque_nm:g} N.m"
                   if self.handover_torque_nm else ""))

    def room_params(self):
        """The room of this variant (a ValueError naming the known rooms for an unknown one)."""
        return room_preset(self.room)


@dataclass(frozen=True)
class TrialSpec:
    seed: int
    switch: bool
    variant: Variant = field(default_factory=Variant)
    # --tlog: write the ground station's <name>.tlog and the simulator's <name>.truth.csv here
    record_dir: str | None = None
    # who turns the old leader at a switch (config.HANDOVERS): "auto", the ground station from
    # the swarm layout (the third blimp keeps following the old leader); "operator", the
    # paper's: the pilot yaws it by hand and the third blimp searches (condition "manual")
    handover: str = "auto"

    @property
    def condition(self) -> str:
        if not self.switch:
            return "noswitch"
        return "switch" if self.handover == "auto" else "manual"

    @property
    def name(self) -> str:
        return f"{self.condition}_{self.seed}"


# ---- course and initial formation --------------------------------------------------------------

@dataclass(frozen=True)
class Course:
    start_ne: tuple[float, float]
    heading_rad: float                          # from the start toward waypoint j (NED yaw)
    waypoints_ne: list[tuple[float, float]]     # [waypoint j, waypoint j+1, goal]


def course(v: Variant, room_length_m: float | None = None,
           room_width_m: float | None = None) -> Course:
    """The start, waypoints j and j+1 and the goal: legs of v.legs_m joined by two turns of
    v.turn_deg in the directions v.turns. Laid out heading north, or east when that fits better,
    then centred in the room (v.room's, unless given; with room behind the start for the
    formation)."""
    if len(v.turns) != 2 or any(c not in "LR" for c in v.turns):
        raise ValueError(f"turns must be two of L/R, e.g. RR or RL, got {v.turns!r}")
    room = v.room_params()
    room_length_m = room.length_m if room_length_m is None else room_length_m
    room_width_m = room.width_m if room_width_m is None else room_width_m
    turn = math.radians(v.turn_deg)
    best = None
    for h0 in (0.0, math.pi / 2, math.pi, -math.pi / 2):
        pts = [np.zeros(2)]
        h = h0
        back = -BEHIND_M * np.array([math.cos(h0), math.sin(h0)])
        for leg, side in zip(v.legs_m, (None, v.turns[0], v.turns[1]), strict=True):
            if side is not None:
                h += turn if side == "R" else -turn   # NED: positive yaw turns right
            pts.append(pts[-1] + leg * np.array([math.cos(h), math.sin(h)]))
        allp = np.array(pts + [back])
        lo, hi = allp.min(0), allp.max(0)
        span = hi - lo
        slack = min(room_length_m - span[0], room_width_m - span[1])
        if best is None or slack > best[0]:
            best = (slack, h0, pts, lo, span)
    slack, h0, pts, lo, span = best
    if slack < 2 * MARGIN_M:
        raise ValueError(f"the course ({v.legs_m} m legs, {v.turn_deg:g} deg {v.turns}) does not "
                         f"fit the {room_length_m:g} m x {room_width_m:g} m room")
    offset = np.array([room_length_m, room_width_m]) / 2 - (lo + span / 2)
    pts = [tuple(float(c) for c in p + offset) for p in pts]
    return Course(pts[0], h0, pts[1:])


class FormationError(ValueError):
    """The initial formation does not fit the room (a clear error, not a traceback)."""


WALL_CLEARANCE_M = 0.6    # an initial position keeps this from every wall


def initial_formation(c: Course, followers: int, rng: np.random.Generator,
                      d_setpoint_m: float = 1.5, room_length_m: float = 12.0,
                      room_width_m: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Random initial formation (paper: "we set the initial formation to be random"): the leader
    at the start facing waypoint j; each follower behind it at a random range (0.8 to 1.4 x the
    distance setpoint from its camera) and bearing (+-60 deg off the leader's tail), at least
    1.1 m from every other blimp, facing the leader within +-20 deg (so it can find it);
    heights 1.0-1.4 m. Returns (positions (N, 3) world NED, yaws (N,))."""
    h0 = c.heading_rad
    pos = [np.array([c.start_ne[0], c.start_ne[1]])]
    yaw = [h0]
    for k in range(followers):
        # the first two as the paper's three blimps; each further pair (rank) may stand
        # farther back and wider, so that six and more fit
        rank = k // 2
        for _attempt in range(2000):
            rng_m = rng.uniform(0.8, 1.4 + 0.35 * rank) * d_setpoint_m + 0.41
            spread = math.radians(60 + 15 * rank)
            off = rng.uniform(-spread, spread)
            ang = h0 + math.pi + off
            p = pos[0] + rng_m * np.array([math.cos(ang), math.sin(ang)])
            inside = (WALL_CLEARANCE_M <= p[0] <= room_length_m - WALL_CLEARANCE_M
                      and WALL_CLEARANCE_M <= p[1] <= room_width_m - WALL_CLEARANCE_M)
            if inside and all(np.linalg.norm(p - q) > 1.1 for q in pos):
                break
        else:
            raise FormationError(
                f"no room for the initial formation of {followers} followers: follower "
                f"{k + 1} found no place 1.1 m from the others and {WALL_CLEARANCE_M:g} m from "
                f"the walls of the {room_length_m:g} m x {room_width_m:g} m room (fewer "
                f"followers, or a course with more room behind its start)")
        to_leader = math.atan2(pos[0][1] - p[1], pos[0][0] - p[0])
        pos.append(p)
        yaw.append(to_leader + rng.uniform(-math.radians(20), math.radians(20)))
    h = rng.uniform(1.0, 1.4, followers + 1)
    h[0] = 1.2
    p3 = np.column_stack([np.array(pos), -h])
    return p3, np.array(yaw)


# ---- the pilot --------------------------------------------------------------------------------

def make_pilot(c: Course, switch: bool, v: Variant):
    """The scripted pilot (groundstation.pilot) on this course; it holds the leader still for
    START_HOLD_S while the followers form up, as an operator would, then flies."""
    from groundstation.pilot import PilotParams, ScriptedPilot

    params = PilotParams(cruise=v.cruise, reaction_delay_s=v.reaction_delay_s,
                         stick_rate_per_s=v.stick_rate_per_s,
                         slow_heading_error_rad=v.turn_slowdown_rad,
                         arrive_radius_m=v.arrive_radius_m, start_hold_s=START_HOLD_S)
    # the turn rule is applied on reaching waypoint j and waypoint j+1 (indices 0 and 1)
    return ScriptedPilot(c.waypoints_ne, switch_at=(0, 1) if switch else (), params=params)


# ---- one trial ----------------------------------------------------------------------------------

def _world(spec: TrialSpec, start_pos: np.ndarray, start_yaw: np.ndarray):
    """A World with the experiment's start. Uses World(start=...) when the simulator offers it,
    else places the airframes before the first step (nothing has run yet: equivalent)."""
    from sitl.frames import euler_to_quat
    from sitl.params import SimParams
    from sitl.world import World

    v = spec.variant
    base = SimParams()
    params = replace(base, camera=replace(base.camera, hfov_rad=math.radians(v.hfov_deg)),
                     room=v.room_params())
    n = v.followers + 1
    kwargs = dict(seed=spec.seed, scenario="line", params=params, radio=v.radio,
                  livery=v.livery)
    if "start" in inspect.signature(World.__init__).parameters:
        from sitl.scenarios import Start
        return World(n, start=Start(start_pos, start_yaw), **kwargs)
    world = World(n, **kwargs)
    world.af.p[:] = start_pos
    world.af.q[:] = euler_to_quat(np.zeros(n), np.zeros(n), start_yaw)
    world.af.sync()
    return world


def _room_size(v: Variant) -> dict:
    """initial_formation's room arguments for the variant's room."""
    room = v.room_params()
    return {"room_length_m": room.length_m, "room_width_m": room.width_m}


def _config(v: Variant):
    from groundstation.config import Calibration, focal_from_fov, sitl_config

    cfg = sitl_config(v.followers + 1, tinted=(v.livery == "tinted"))
    # the handover's options the variant sets (0: the swarm file's)
    handover = {k: x for k, x in (("handover_brake_per_m_s", v.handover_brake_per_m_s),
                                  ("handover_torque_nm", v.handover_torque_nm)) if x}
    if handover:
        cfg = replace(cfg, formation=replace(cfg.formation, **handover))
    w, h = 320, 240
    cal = Calibration(focal_from_fov(w, math.radians(v.hfov_deg)), (w / 2, h / 2), (w, h))
    return replace(cfg, blimps=tuple(replace(b, calibration=cal) for b in cfg.blimps))


def trajectory_from_samples(samples, order: tuple[int, ...]) -> metrics.Trajectory:
    """sitl.lockstep.Sample list -> metrics.Trajectory."""
    t = np.array([s.t_s for s in samples])
    pos = np.array([[s.positions[k][:2] for k in order] for s in samples])
    leader = np.array([s.leader for s in samples])
    follows = np.array([[s.follows[k] for k in order] for s in samples])
    valid = np.array([[s.valid.get(k, True) if s.follows[k] else True for k in order]
                      for s in samples], dtype=bool)
    true_d = np.array([[s.true_m.get(k, math.nan) if s.follows[k] else math.nan for k in order]
                       for s in samples])
    return metrics.Trajectory(t, pos, leader, follows, valid, true_d, tuple(order))


@dataclass
class TrialResult:
    spec: TrialSpec
    metrics: dict
    course: Course
    order: tuple[int, ...]
    columns: dict            # per-sample arrays (t_s, pos_m, leader, follows, valid, ...)
    swarm_log: list[str]
    collisions: int
    wall_s: float

    def summary(self) -> dict:
        return {"name": self.spec.name, "seed": self.spec.seed, "switch": self.spec.switch,
                "condition": self.spec.condition,
                "variant": asdict(self.spec.variant), **self.metrics,
                "collisions": self.collisions, "wall_s": round(self.wall_s, 3),
                "waypoints_ne": self.course.waypoints_ne, "start_ne": self.course.start_ne}


class TrialTruthLog(TruthLog):
    """The simulator's ground truth of a recorded trial (sitl/log.py's CSV, `pose` rows), one
    row per blimp at every control step, with the values the runner scores (World.pose) written
    exactly (repr: each reads back as the same float64), and the camera mount
    (`# camera_x_m=...`), so that `blimp-log metrics` rebuilds the runner's Trajectory bit for
    bit. Written by the simulator side only; the ground station never reads it."""

    def __init__(self, path, world):
        super().__init__(path, world)
        self._f.write(truth_format.camera_line(world.params.camera.position_m[0]))

    def poses(self, time_us: int) -> None:
        w = self._world
        lines = []
        for k in range(w.n):
            p = w.pose(k + 1)
            vals = [*p["position_m"], p["roll_rad"], p["pitch_rad"], p["yaw_rad"],
                    *p["velocity_m_s"], *p["rate_rad_s"], *w.af.rotor_state[k]]
            lines.append(truth_format.pose_line(time_us, w.sysids[k], vals, exact=True))
        self._f.write("".join(lines))


def _recorders(spec: TrialSpec, world):
    """(SessionLog of <name>.tlog, TrialTruthLog of <name>.truth.csv) for a recorded trial, each
    file started afresh; (None, None) otherwise."""
    if spec.record_dir is None:
        return None, None
    from groundstation.app import SessionLog

    folder = Path(spec.record_dir)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{spec.name}.tlog").unlink(missing_ok=True)   # SessionLog appends
    return (SessionLog(folder, f"{spec.name}.tlog", frames_name=None),
            TrialTruthLog(folder / f"{spec.name}.truth.csv", world))


def _formation_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, 7]))


def run_trial(spec: TrialSpec) -> TrialResult:
    """One lockstep trial: World (firmware in the loop) + the ground station's Pipeline."""
    from sitl.lockstep import LockstepSession

    wall0 = time.perf_counter()
    v = spec.variant
    c = course(v)
    start_pos, start_yaw = initial_formation(c, v.followers, _formation_rng(spec.seed),
                                             **_room_size(v))
    cfg = _config(v)
    cfg = replace(cfg, formation=replace(cfg.formation, handover=spec.handover,
                                         handover_keep_tracks=spec.handover == "auto"))
    pilot = make_pilot(c, spec.switch, v)
    with _world(spec, start_pos, start_yaw) as world:
        tlog, truth = _recorders(spec, world)
        session = LockstepSession(world, cfg, pilot, log=tlog)
        yaws: list[list[float]] = []   # each blimp's true heading per sample (the bearing
        # diagnostic: the operator's view has it, the control path does not)
        session.samplers.append(lambda now, poses: yaws.append(
            [poses[k].yaw_rad for k in cfg.order]))
        yawing: list[tuple[float, bool]] = []   # per sample: (t, the pilot's yaw stick is on)
        session.samplers.append(lambda now, poses: yawing.append(
            (now, abs(session.pipeline.last_command.yaw) > OPERATOR_STICK)))
        if truth is not None:          # a recorded trial: the ground truth at every sample
            session.samplers.append(lambda now, poses: truth.poses(world.time_us))
        layout_rows = LayoutSampler(session.pipeline, cfg.order)
        session.samplers.append(layout_rows)
        slots: list[list[tuple[float, float]]] = []   # the slot each blimp flew (range, bearing)

        def flown(now: float, poses: dict) -> None:
            got = [session.pipeline.flown_slot.get(k) for k in cfg.order]
            slots.append([(g.range_m, g.bearing_rad) if g else (math.nan, math.nan)
                          for g in got])
        session.samplers.append(flown)
        try:
            done_at = None
            while session.now_s < v.time_limit_s:
                session.run(1.0)
                if pilot.done and done_at is None:
                    done_at = session.now_s
                if done_at is not None and session.now_s >= done_at + SETTLE_S:
                    break
        finally:
            if truth is not None:          # the contacts, after the poses (blimp-log metrics)
                truth.collisions(world.collisions)
            for recorder in (tlog, truth):
                if recorder is not None:
                    recorder.close()
        samples = session.samples
        yaws = np.array(yaws)
        cam_x = float(world.params.camera.position_m[0])
        # blimp-blimp contact starts: the room reports each once per blimp of the pair
        collisions = sum(1 for e in world.collisions if str(e.other).startswith("blimp")) // 2
        contact_s = world.room.contact_s(world.time_us)
        swarm_log = session.pipeline.swarm.log_lines()
        events = list(session.pipeline.events)
    order = cfg.order
    traj = trajectory_from_samples(samples, order)
    m = metrics.evaluate(traj, c.waypoints_ne, cfg.formation.d_setpoint_m,
                         arrive_radius_m=v.arrive_radius_m)
    roles = np.array([[s.roles[k] for k in order] for s in samples])
    est = np.array([[s.estimated_m.get(k, math.nan) for k in order] for s in samples])
    heights = np.array([[s.positions[k][2] for k in order] for s in samples])
    cols = {"t_s": traj.t_s, "pos_m": traj.pos_m, "height_m": heights, "leader": traj.leader,
            "follows": traj.follows, "roles": roles, "valid": traj.valid,
            "est_d_m": est, "true_d_m": traj.true_d_m,
            "area_m2": metrics.formation_area(traj.pos_m), "yaw_rad": yaws,
            "bearing_rad": metrics.target_bearing(traj.pos_m, yaws, traj.follows, order, cam_x)}
    md = m.as_dict()
    # diagnostic: how near the edge of the field of view the followed blimp came (after the
    # formation formed; a searching blimp's target is often far outside, so followers only)
    after = traj.t_s >= (m.acquired_s if math.isfinite(m.acquired_s) else math.inf)
    fol = np.array([[r == 2 for r in row] for row in roles]) & after[:, None]
    b = np.abs(cols["bearing_rad"][fol])
    md["peak_bearing_deg"] = float(np.degrees(np.nanmax(b))) if b.size else math.nan
    md["p95_bearing_deg"] = float(np.degrees(np.nanpercentile(b, 95))) if b.size else math.nan
    # contacts (docs/experiment.md "Contacts"): time two hulls touched, and the closest approach
    md["contact_s"] = contact_s
    md["min_centre_distance_m"] = min_centre_distance_m(heights, traj.pos_m)
    md["switch_timeline"] = switch_timeline(events, traj, yawing)
    t_j = m.waypoint_s[0] if math.isfinite(m.waypoint_s[0]) else traj.t_s[-1]
    window = traj.t_s >= t_j - metrics.BEFORE_TURN_S          # the evaluation window's start
    md.update(tree_scores(traj, yaws, np.array(slots).reshape(len(samples), len(order), 2),
                          fol & window[:, None], cam_x))
    lay = layout_rows.score(traj.t_s, m.acquired_s)
    md.update({f"layout_{k}": v for k, v in asdict(lay).items()})
    return TrialResult(spec, md, c, order, cols, swarm_log, collisions,
                       time.perf_counter() - wall0)


def tree_scores(traj: metrics.Trajectory, yaws: np.ndarray, slots: np.ndarray,
                following: np.ndarray, cam_x: float) -> dict:
    """Issue 17's diagnostics over the samples where a blimp follows in the evaluation window
    (from 6 s before waypoint j, after the formation formed): the deepest chain
    (metrics.tree_depth), the RMS of each follower's true distance from its slot by its depth
    in the tree (metrics.slot_error_m; "1": the leader's followers), and per blimp the share of
    those samples with its line of sight to whom it follows through a third hull
    (metrics.sight_blocked)."""
    order = traj.order
    depth = metrics.tree_depth(traj.follows, order)
    err = metrics.slot_error_m(traj.pos_m, yaws, traj.follows, order, slots[..., 0],
                               slots[..., 1], cam_x)
    blocked = metrics.sight_blocked(traj.pos_m, yaws, traj.follows, order, cam_x)
    by_depth = {}
    for d in sorted(set(depth[following].tolist()) - {-1, 0}):
        e = err[following & (depth == d)]
        e = e[np.isfinite(e)]
        by_depth[str(d)] = float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan
    occluded = {str(s): float(np.mean(blocked[following[:, k], k]))
                for k, s in enumerate(order) if following[:, k].any()}
    return {"tree_depth_max": int(depth[following].max()) if following.any() else 0,
            "slot_error_rms_by_depth_m": by_depth, "occluded_share": occluded}


LAYOUT_KEYS = ("layout_observable_share", "layout_position_rms_m", "layout_heading_rms_deg",
               "layout_observable_s", "layout_fallback_share")


class LayoutSampler:
    """Per sample and blimp, the ground station's swarm layout (the estimate its formation
    used at that control step) against the simulator's truth, in the leader's frame: whether
    the blimp is a non-leader, observable, near a blimp it sees or that sees it
    (metrics.LAYOUT_NEAR_M), its position and relative-heading errors, its formation mode.
    Truth is for the score only; the layout never sees it."""

    def __init__(self, pipeline, order: tuple[int, ...]):
        self.pipeline, self.order = pipeline, tuple(order)
        self.rows: list[list[tuple]] = []

    def __call__(self, now: float, poses) -> None:
        pl = self.pipeline
        est = pl.layout_now(now)
        row = []
        for k in self.order:
            b = est.blimps.get(k) if est is not None else None
            if est is None or k == est.leader or b is None:
                row.append((k != pl.swarm.leader, False, False, math.nan, math.nan,
                            pl.status[k].slot_mode))
                continue
            lead, p = poses[est.leader], poses[k]
            c, s = math.cos(lead.yaw_rad), math.sin(lead.yaw_rad)
            dn, de = p.north_m - lead.north_m, p.east_m - lead.east_m
            x, y = dn * c + de * s, -dn * s + de * c
            near = b.observable and any(
                math.hypot(poses[o].north_m - p.north_m, poses[o].east_m - p.east_m)
                <= metrics.LAYOUT_NEAR_M and (pl.sees(o, k, now) or pl.sees(k, o, now))
                for o in self.order if o != k)
            row.append((True, b.observable, near, math.hypot(b.x_m - x, b.y_m - y),
                        math.remainder(b.heading_rad - (p.yaw_rad - lead.yaw_rad),
                                       2.0 * math.pi),
                        pl.status[k].slot_mode))
        self.rows.append(row)

    def score(self, t_s: np.ndarray, after_s: float) -> metrics.LayoutScore:
        """metrics.layout_score over the samples from after_s (the formation's acquisition; the
        whole trial where it never formed)."""
        n = len(self.order)
        cols = [[[r[k][f] for k in range(n)] for r in self.rows] for f in range(6)]
        non_leader, observable, near = (np.array(c, dtype=bool).reshape(-1, n)
                                        for c in cols[:3])
        pos, head = (np.array(c, dtype=float).reshape(-1, n) for c in cols[3:5])
        mode = np.array(cols[5], dtype=object).reshape(-1, n)
        return metrics.layout_score(t_s, non_leader, observable, near, pos, head, mode,
                                    after_s if math.isfinite(after_s) else -math.inf)


OPERATOR_STICK = 0.05    # a yaw stick beyond this is the operator yawing (workload)


def switch_timeline(events, traj: metrics.Trajectory,
                    yawing: list[tuple[float, bool]]) -> list[dict]:
    """One entry per switch request (the swarm's typed events): when it was asked for, when it
    happened (the tick of mutual visibility: switched_s - requested_s), or when it was given
    up; when every blimp that does not lead held a valid track of whom it follows from then on
    (all_valid_s); and the operator's workload: the seconds the yaw stick was on while it was
    pending (operator_yaw_s). Times are session seconds; None where it did not happen."""
    from groundstation.events import SwitchCancelled, Switched, SwitchRequested

    out: list[dict] = []
    open_: dict | None = None
    for e in events:
        if isinstance(e, SwitchRequested):
            if open_ is None or open_["new_leader"] != e.new_leader:
                open_ = {"requested_s": e.t_s, "new_leader": e.new_leader, "source": e.source,
                         "switched_s": None, "given_up_s": None, "all_valid_s": None}
                out.append(open_)
        elif isinstance(e, Switched) and open_ is not None and e.new_leader == open_["new_leader"]:
            open_["switched_s"], open_ = e.t_s, None
        elif isinstance(e, SwitchCancelled) and open_ is not None:
            open_["given_up_s"], open_ = e.t_s, None
    t = traj.t_s
    valid = np.all(traj.valid | (traj.follows == 0), axis=1)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for entry in out:
        end = entry["switched_s"] if entry["switched_s"] is not None else entry["given_up_s"]
        end = end if end is not None else math.inf
        entry["operator_yaw_s"] = round(step * sum(
            1 for ts, on in yawing if on and entry["requested_s"] <= ts < end), 3)
        if entry["switched_s"] is not None:
            k = int(np.searchsorted(t, entry["switched_s"] - 1e-9))
            ok = np.nonzero(valid[k:])[0]
            entry["all_valid_s"] = float(t[k + ok[0]]) if ok.size else None
    return out


def switch_phases(rows: list[dict]) -> dict:
    """Median and 95th percentile over the switches of a condition's trials: request ->
    switched (mutual visibility), switched -> every non-leader valid, request -> every
    non-leader valid, the operator's yaw seconds; how many requests were given up."""
    entries = [e for r in rows for e in r.get("switch_timeline", [])]

    def stat(values):
        v = [x for x in values if x is not None]
        return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
                "n": len(v)} if v else None

    done = [e for e in entries if e["switched_s"] is not None]
    return {
        "requests": len(entries),
        "given_up": sum(1 for e in entries if e["given_up_s"] is not None),
        "request_to_switch_s": stat(e["switched_s"] - e["requested_s"] for e in done),
        "switch_to_all_valid_s": stat(None if e["all_valid_s"] is None
                                      else e["all_valid_s"] - e["switched_s"] for e in done),
        "request_to_all_valid_s": stat(None if e["all_valid_s"] is None
                                       else e["all_valid_s"] - e["requested_s"] for e in done),
        "operator_yaw_s": stat(e["operator_yaw_s"] for e in entries),
    }


def min_centre_distance_m(heights_m: np.ndarray, pos_ne_m: np.ndarray) -> float:
    """The closest any two blimps' centres came over the samples (3-D, true positions) [m]."""
    p = np.concatenate([pos_ne_m, heights_m[:, :, None]], axis=2)      # (T, N, 3)
    if p.shape[1] < 2:
        return math.nan
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
    i, j = np.triu_indices(p.shape[1], 1)
    return float(d[:, i, j].min())


def synthetic_trial(spec: TrialSpec) -> TrialResult:
    """A cheap stand-in for run_trial (no simulator): the formation moves along the course with
    seeded noise on the followers' offsets. For testing the runners, the outputs and the Dask
    mode, and for measuring their overhead."""
    wall0 = time.perf_counter()
    c = course(spec.variant)
    rng = np.random.default_rng(spec.seed)
    path = np.array([c.start_ne] + list(c.waypoints_ne))
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.linspace(0.0, seg.sum() + 1.0, 200)
    lead = np.column_stack([np.interp(s, np.r_[0, np.cumsum(seg)], path[:, i]) for i in (0, 1)])
    back = np.roll(lead, 40, axis=0)
    back[:40] = lead[0]
    n = spec.variant.followers + 1
    pos = np.stack([lead] + [back + rng.normal(0, 0.3, 2) + (k - n / 2) * 0.6
                             for k in range(1, n)], axis=1)
    t = np.arange(len(s)) * 0.25
    order = tuple(range(1, n + 1))
    follows = np.tile([0] + [1] * (n - 1), (len(t), 1))
    valid = rng.random((len(t), n)) > 0.02
    valid[:, 0] = True
    true_d = np.linalg.norm(pos - pos[:, :1], axis=2)
    true_d[:, 0] = math.nan
    traj = metrics.Trajectory(t, pos, np.ones(len(t), int), follows, valid, true_d, order)
    m = metrics.evaluate(traj, c.waypoints_ne, 1.5)
    cols = {"t_s": t, "pos_m": pos, "height_m": np.full((len(t), n), 1.2), "leader": traj.leader,
            "follows": follows, "roles": np.where(follows == 0, 1, 2), "valid": valid,
            "est_d_m": true_d, "true_d_m": true_d, "area_m2": metrics.formation_area(pos)}
    return TrialResult(spec, m.as_dict(), c, order, cols, [], 0, time.perf_counter() - wall0)


def trajectory_of(result: TrialResult) -> metrics.Trajectory:
    c = result.columns
    return metrics.Trajectory(c["t_s"], c["pos_m"], c["leader"], c["follows"], c["valid"],
                              c["true_d_m"], result.order)


# ---- running many -------------------------------------------------------------------------------

class Progress:
    """A one-line progress bar on stderr: done/total, rate, time left."""

    def __init__(self, total: int, stream=None, width: int = 30):
        self.total, self.done, self.width = total, 0, width
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()

    def step(self, note: str = "") -> None:
        self.done += 1
        el = time.monotonic() - self.t0
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * self.width)
        left = el / self.done * (self.total - self.done) if self.done else 0.0
        self.stream.write(f"\r[{bar:<{self.width}}] {self.done}/{self.total} "
                          f"{el:5.0f} s, ~{left:4.0f} s left {note:<24}")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _init_worker(firmware_built: bool = False) -> None:
    # one trial is one process: keep numpy/OpenCV from fanning out over the other workers' cores
    import cv2

    cv2.setNumThreads(1)
    if firmware_built:              # run_many ran `make fw-sitl` once for every worker
        from sitl import firmware

        firmware.assume_built()
    # the simulator's and the ground station's imports (about 2.4 s, most of it scipy.stats by
    # way of filterpy) once per worker as it starts, not inside its first trial's wall_s
    import sitl.lockstep  # noqa: F401
    import sitl.world  # noqa: F401


def _build_firmware() -> bool:
    """`make fw-sitl` once for a whole campaign (each worker would run it again, 0.3-3 s);
    False where it fails, so that each trial reports the failure as it did."""
    from sitl import firmware

    try:
        firmware.build()
    except firmware.FirmwareMissing:
        return False
    return True


def run_many(specs: list, fn: Callable = run_trial, jobs: int | None = None,
             cluster: str | None = None, progress: bool = True) -> list:
    """fn over specs, results in the order of specs: on a Dask cluster (scheduler address or a
    distributed.Client), else over `jobs` local processes (default: every core), else inline
    (jobs=1)."""
    bar = Progress(len(specs)) if progress else None
    results: list = [None] * len(specs)
    if cluster is not None:
        from distributed import Client, as_completed

        client = cluster if isinstance(cluster, Client) else Client(cluster)
        try:
            futures = client.map(fn, specs, pure=False)
            index = {f.key: k for k, f in enumerate(futures)}
            for fut in as_completed(futures):
                results[index[fut.key]] = fut.result()
                if bar:
                    bar.step()
        finally:
            if not isinstance(cluster, Client):
                client.close()
        return results
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or len(specs) <= 1:
        for k, s in enumerate(specs):
            results[k] = fn(s)
            if bar:
                bar.step()
        return results
    ctx = multiprocessing.get_context("spawn")  # no forked copies of loaded firmware libraries
    built = fn is run_trial and _build_firmware()
    with ctx.Pool(min(jobs, len(specs)), initializer=_init_worker, initargs=(built,)) as pool:
        for k, r in pool.imap_unordered(_indexed, [(fn, k, s) for k, s in enumerate(specs)]):
            results[k] = r
            if bar:
                bar.step()
    return results


def _indexed(job):
    fn, k, spec = job
    return k, fn(spec)


# --switch: which conditions; "manual" is the paper's handover (the pilot yaws the old leader)
CONDITIONS = {"on": ("switch",), "off": ("noswitch",), "both": ("switch", "noswitch"),
              "manual": ("manual",), "all": ("switch", "manual", "noswitch")}


def condition_of(row: dict) -> str:
    """A trial summary's condition (campaigns recorded before "manual" have only "switch")."""
    return row.get("condition", "switch" if row["switch"] else "noswitch")


def specs_for(trials: int, seed: int, switch: str, variant: Variant) -> list[TrialSpec]:
    """The same seeds for every condition (paired trials)."""
    conds = CONDITIONS[switch]
    return [TrialSpec(seed + k, c != "noswitch", variant,
                      handover="operator" if c == "manual" else "auto")
            for c in conds for k in range(trials)]


# ---- summaries and outputs ----------------------------------------------------------------------

def _row(r) -> dict:
    """A trial as its summary dict (a TrialResult, or the <name>.json a campaign wrote)."""
    return r.summary() if isinstance(r, TrialResult) else r


def condition_summary(results: list) -> dict:
    """Per condition: completion rate with its 95% Wilson interval, mean area RMSE and the
    other means with 95% t intervals. Takes TrialResults or their summary dicts."""
    rows = [_row(r) for r in results]
    out = {}
    for cond in ("switch", "manual", "noswitch"):
        rs = [r for r in rows if condition_of(r) == cond]
        sw = cond != "noswitch"
        if not rs:
            continue
        k = sum(1 for r in rs if r["completed"])
        lo, hi = metrics.wilson_interval(k, len(rs))
        row = {"trials": len(rs), "completed": k, "rate": k / len(rs), "rate_ci95": [lo, hi]}
        for key in ("area_rmse_m2", "average_area_m2", "area_std_m2", "distance_error_rms_m",
                    "blind_s", "longest_gap_s"):
            m, a, b = metrics.mean_interval(r[key] for r in rs)
            row[key] = {"mean": m, "ci95": [a, b]}
        row["collisions"] = sum(r["collisions"] for r in rs)
        starts = [r["collisions"] for r in rs]          # contact starts per trial
        row["contact_starts"] = {"median": float(np.median(starts)),
                                 "p95": float(np.percentile(starts, 95)),
                                 "trials_with_contact": sum(1 for c in starts if c)}
        # campaigns recorded before these metrics existed have no contact time or distance
        for key in ("contact_s", "min_centre_distance_m", *LAYOUT_KEYS):
            vals = [r[key] for r in rs if key in r]
            if vals:
                m, a, b = metrics.mean_interval(vals)
                row[key] = {"mean": m, "ci95": [a, b]}
        if sw and any("switch_timeline" in r for r in rs):
            row["switch_phases"] = switch_phases(rs)
        tree = tree_summary(rs)
        if tree:
            row["tree"] = tree
        out[cond] = row
    return out


def tree_summary(rows: list[dict]) -> dict | None:
    """Over a condition's trials that flew a follow tree (tree_depth_max 2 or more; None when
    none did, as with three blimps): the deepest chain, the mean over trials of each depth's
    slot error RMS, and the mean occluded share over blimps and trials (tree_scores)."""
    rs = [r for r in rows if r.get("tree_depth_max", 0) >= 2]
    if not rs:
        return None
    by_depth: dict[str, list[float]] = {}
    for r in rs:
        for d, v in r.get("slot_error_rms_by_depth_m", {}).items():
            if math.isfinite(v):
                by_depth.setdefault(d, []).append(v)
    occ = [v for r in rs for v in r.get("occluded_share", {}).values()]
    return {"trials": len(rs), "depth_max": max(r["tree_depth_max"] for r in rs),
            "slot_error_rms_by_depth_m": {d: float(np.mean(v))
                                          for d, v in sorted(by_depth.items())},
            "occluded_share": float(np.mean(occ)) if occ else math.nan}


def paired_summary(results: list) -> dict | None:
    """Same seeds in both conditions: how many seeds only one condition completed, and the
    mean paired difference of area RMSE (switch - no switch) with its 95% t interval."""
    rows = [_row(r) for r in results]
    on = {r["seed"]: r for r in rows if condition_of(r) == "switch"}
    off = {r["seed"]: r for r in rows if condition_of(r) == "noswitch"}
    seeds = sorted(set(on) & set(off))
    if not seeds:
        return None
    done = {s: (on[s]["completed"], off[s]["completed"]) for s in seeds}
    only_on = sum(1 for a, b in done.values() if a and not b)
    only_off = sum(1 for a, b in done.values() if b and not a)
    diff = [on[s]["area_rmse_m2"] - off[s]["area_rmse_m2"] for s in seeds]
    m, a, b = metrics.mean_interval(diff)
    return {"pairs": len(seeds), "only_switch_completed": only_on,
            "only_noswitch_completed": only_off,
            "area_rmse_diff_m2": {"mean": m, "ci95": [a, b]}}


def merge(dirs: list, out: Path | None = None) -> dict:
    """The per-trial <name>.json of several campaign folders (e.g. seeds 1-6 and 7-20 of one
    variant) summarised as one: {conditions, paired, trials}; written to out/summary.json when
    out is given."""
    rows = {}
    for d in dirs:
        for f in sorted([*Path(d).glob("*switch_*.json"), *Path(d).glob("manual_*.json")]):
            r = json.loads(f.read_text())
            rows[(condition_of(r), r["seed"])] = r
    rs = list(rows.values())
    summ = {"conditions": condition_summary(rs), "paired": paired_summary(rs),
            "variant": rs[0]["variant"] if rs else None, "sources": [str(d) for d in dirs]}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summ, indent=2, default=float) + "\n")
    return summ


def table(results: list[TrialResult], max_rows: int = 30) -> str:
    """Table I's shape (one row per trial; the first max_rows), then the per-condition rates."""
    lines = [f"{'Test case':<22}{'Completed':>10}{'Average Area':>14}{'Area RMSE':>11}"
             f"{'Blind s':>9}{'Contacts':>10}  why not"]
    for k, r in enumerate(results[:max_rows]):
        m = r.metrics
        lines.append(f"{'Case ' + str(k + 1) + ' ' + r.spec.name:<22}"
                     f"{'Yes' if m['completed'] else 'No':>10}{m['average_area_m2']:>14.2f}"
                     f"{m['area_rmse_m2']:>11.2f}{m['blind_s']:>9.1f}{r.collisions:>10}"
                     f"  {m['why_not']}")
    if len(results) > max_rows:
        lines.append(f"... {len(results) - max_rows} more trials in trials.csv")
    lines.append("")
    summ = condition_summary(results)
    lines.append(f"{'condition':<10}{'completed':>11}{'rate [95% CI]':>24}"
                 f"{'area RMSE m^2 [95% CI]':>28}{'avg area':>10}{'blind s':>9}"
                 f"{'contacts (median, p95)':>24}")
    for name, row in summ.items():
        lo, hi = row["rate_ci95"]
        ar = row["area_rmse_m2"]
        lines.append(f"{name:<10}{row['completed']:>5}/{row['trials']:<5}"
                     f"{row['rate'] * 100:>9.0f}% [{lo * 100:3.0f}, {hi * 100:3.0f}]%"
                     f"{ar['mean']:>12.2f} [{ar['ci95'][0]:5.2f}, {ar['ci95'][1]:5.2f}]"
                     f"{row['average_area_m2']['mean']:>10.2f}{row['blind_s']['mean']:>9.1f}"
                     f"{row['contact_starts']['median']:>16.1f}, "
                     f"{row['contact_starts']['p95']:.1f}")
    for name, row in summ.items():
        ph = row.get("switch_phases")
        if not ph or not ph["requests"]:
            continue
        parts = []
        for key, label in (("request_to_switch_s", "request -> switched"),
                           ("switch_to_all_valid_s", "switched -> all valid"),
                           ("request_to_all_valid_s", "request -> all valid"),
                           ("operator_yaw_s", "operator yaw")):
            if ph[key]:
                parts.append(f"{label} {ph[key]['median']:.1f} / {ph[key]['p95']:.1f} s")
        lines.append(f"{name} switches (median / p95): " + ", ".join(parts)
                     + f"; {ph['given_up']} of {ph['requests']} requests given up")
    for name, row in summ.items():
        if "layout_position_rms_m" not in row:
            continue
        def mean(key, scale=1.0, row=row):
            return row[key]["mean"] * scale
        lines.append(f"{name} layout against truth (means): observable "
                     f"{mean('layout_observable_share', 100):.0f}% of follower samples, "
                     f"position RMS {mean('layout_position_rms_m'):.2f} m (within "
                     f"{metrics.LAYOUT_NEAR_M} m of an observer), heading RMS "
                     f"{mean('layout_heading_rms_deg'):.1f} deg, all observable by "
                     f"{mean('layout_observable_s'):.1f} s, slot fallback "
                     f"{mean('layout_fallback_share', 100):.0f}%")
    for name, row in summ.items():
        tree = row.get("tree")
        if not tree:
            continue
        errs = ", ".join(f"depth {d} {v:.2f} m"
                         for d, v in tree["slot_error_rms_by_depth_m"].items())
        lines.append(f"{name} follow tree ({tree['trials']} trials, means): chains up to "
                     f"{tree['depth_max']} links; slot error RMS {errs}; the sight line "
                     f"through a third hull in {tree['occluded_share'] * 100:.0f}% of follower "
                     f"samples")
    pair = paired_summary(results)
    if pair:
        d = pair["area_rmse_diff_m2"]
        lines.append(f"paired over {pair['pairs']} seeds: only-switch completed "
                     f"{pair['only_switch_completed']}, only-noswitch completed "
                     f"{pair['only_noswitch_completed']}; area RMSE switch - noswitch "
                     f"{d['mean']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}] m^2")
    return "\n".join(lines)


SUMMARY_FIELDS = ("name", "seed", "switch", "condition", "completed", "why_not", "average_area_m2",
                  "reference_area_m2", "area_rmse_m2", "area_std_m2", "distance_error_rms_m",
                  "distance_error_mean_m", "blind_s", "longest_gap_s", "longest_reacquire_s",
                  "switches", "end_goal_distance_m", "end_formation_m", "acquired_s",
                  "peak_bearing_deg", "p95_bearing_deg", "collisions", "contact_s",
                  "min_centre_distance_m", *LAYOUT_KEYS, "wall_s")


def write_samples_csv(result: TrialResult, path: Path) -> None:
    """One row per control step: t, leader, and per blimp k: n, e, h, role, follows, valid,
    estimated and true distance; then the formation area."""
    c, order = result.columns, result.order
    head = ["t_s", "leader"]
    for s in order:
        head += [f"n{s}_m", f"e{s}_m", f"h{s}_m", f"role{s}", f"follows{s}", f"valid{s}",
                 f"est_d{s}_m", f"true_d{s}_m"]
    head.append("area_m2")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        for i in range(len(c["t_s"])):
            row = [f"{c['t_s'][i]:.3f}", int(c["leader"][i])]
            for k in range(len(order)):
                row += [f"{c['pos_m'][i, k, 0]:.4f}", f"{c['pos_m'][i, k, 1]:.4f}",
                        f"{c['height_m'][i, k]:.4f}", int(c["roles"][i, k]),
                        int(c["follows"][i, k]), int(bool(c["valid"][i, k])),
                        f"{c['est_d_m'][i, k]:.4f}", f"{c['true_d_m'][i, k]:.4f}"]
            row.append(f"{c['area_m2'][i]:.5f}")
            w.writerow(row)


def read_samples_csv(path: str | Path) -> metrics.Trajectory:
    """The per-trial CSV back into a metrics.Trajectory (what `blimp-log metrics` can reuse)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    order = tuple(int(k[7:]) for k in rows[0] if k.startswith("follows"))
    t = np.array([float(r["t_s"]) for r in rows])
    pos = np.array([[[float(r[f"n{s}_m"]), float(r[f"e{s}_m"])] for s in order] for r in rows])
    leader = np.array([int(r["leader"]) for r in rows])
    follows = np.array([[int(r[f"follows{s}"]) for s in order] for r in rows])
    valid = np.array([[r[f"valid{s}"] == "1" for s in order] for r in rows], dtype=bool)
    true_d = np.array([[float(r[f"true_d{s}_m"]) for s in order] for r in rows])
    return metrics.Trajectory(t, pos, leader, follows, valid, true_d, order)


COLOURS = ("tab:red", "tab:green", "tab:blue", "tab:orange", "tab:purple", "tab:brown")


def plot_trial(result: TrialResult, path: Path) -> None:
    """Top view like the paper's Figs. 7-8: each blimp's track, the course, the formation
    triangle every few seconds, where the lead changed hands and where tracks were lost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c, order, cr = result.columns, result.order, result.course
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    pts = [cr.start_ne] + list(cr.waypoints_ne)
    ax.plot([p[1] for p in pts], [p[0] for p in pts], "k--", lw=0.8, label="course")
    for p, name in zip(pts, ("start", "waypoint j", "waypoint j+1", "goal"), strict=False):
        ax.plot(p[1], p[0], "ks", ms=5)
        ax.annotate(name, (p[1], p[0]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    pos, t = c["pos_m"], c["t_s"]
    for k, s in enumerate(order):
        col = COLOURS[k % len(COLOURS)]
        ax.plot(pos[:, k, 1], pos[:, k, 0], color=col, lw=1.2, label=f"blimp {s}")
        lead = c["leader"] == s
        ax.plot(np.where(lead, pos[:, k, 1], np.nan), np.where(lead, pos[:, k, 0], np.nan),
                color=col, lw=3.0, alpha=0.5)
        lost = (c["follows"][:, k] != 0) & ~c["valid"][:, k]
        ax.plot(pos[lost, k, 1], pos[lost, k, 0], "x", color=col, ms=3)
    if len(order) >= 3:
        for i in range(0, len(t), max(1, int(round(4.0 / max(np.median(np.diff(t)), 1e-3))))):
            tri = pos[i, :3]
            ax.fill(tri[:, 1], tri[:, 0], color="grey", alpha=0.12, lw=0)
    for tc, old, new in metrics.leader_changes(t, c["leader"]):
        k = order.index(new)
        i = int(np.searchsorted(t, tc))
        ax.plot(pos[i, k, 1], pos[i, k, 0], "*", color="k", ms=11)
        ax.annotate(f"{old}->{new}", (pos[i, k, 1], pos[i, k, 0]), textcoords="offset points",
                    xytext=(5, -10), fontsize=8)
    m = result.metrics
    ax.set_title(f"{result.spec.name}: {'completed' if m['completed'] else 'not completed'}, "
                 f"area {m['average_area_m2']:.2f} m^2, RMSE {m['area_rmse_m2']:.2f} m^2",
                 fontsize=10)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_xlim(0, 8)
    ax.set_ylim(0, 12)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(results: list[TrialResult], out: Path, plots: int = 3) -> None:
    """trials.csv, summary.json, per trial <name>.csv / <name>.json, and the first `plots`
    trials of each condition as <name>.png (-1: all)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=SUMMARY_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in results:
            w.writerow(r.summary())
    (out / "summary.json").write_text(json.dumps(
        {"conditions": condition_summary(results), "paired": paired_summary(results),
         "variant": asdict(results[0].spec.variant) if results else None,
         "tolerances": {"dropout_s": metrics.DROPOUT_TOLERANCE_S,
                        "reacquire_s": metrics.REACQUIRE_S, "acquire_s": metrics.ACQUIRE_S,
                        "goal_radius_m": metrics.GOAL_RADIUS_M,
                        "before_turn_s": metrics.BEFORE_TURN_S}},
        indent=2, default=float) + "\n")
    plotted = {"switch": 0, "manual": 0, "noswitch": 0}
    for r in results:
        (out / f"{r.spec.name}.json").write_text(json.dumps(
            {**r.summary(), "swarm_log": r.swarm_log}, indent=2, default=float) + "\n")
        write_samples_csv(r, out / f"{r.spec.name}.csv")
        if plots < 0 or plotted[r.spec.condition] < plots:
            plot_trial(r, out / f"{r.spec.name}.png")
            plotted[r.spec.condition] += 1


# ---- command line -------------------------------------------------------------------------------

def build_parser(prog: str = "blimp-sitl experiment") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per condition")
    ap.add_argument("--switch", choices=tuple(CONDITIONS), default="both",
                    help="conditions: on (switching, automatic handover), off (none), both, "
                         "manual (the paper's handover: the pilot yaws the old leader), all")
    ap.add_argument("--seed", type=int, default=1, help="first seed (trial k uses seed + k)")
    ap.add_argument("--out", default="build/experiment", help="output folder")
    ap.add_argument("--jobs", type=int, default=0, help="local processes (default: every core)")
    ap.add_argument("--cluster", default=None,
                    help="a Dask scheduler address (tcp://host:8786): run the trials there")
    ap.add_argument("--plots", type=int, default=3, help="PNG plots per condition (-1: all)")
    ap.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                    help="run nothing: summarise the trials of these output folders into --out")
    ap.add_argument("--tlog", action="store_true",
                    help="also record each trial: the ground station's <name>.tlog and the "
                         "simulator's ground truth <name>.truth.csv in --out (blimp-log "
                         "metrics/plot read them)")
    d = Variant()
    ap.add_argument("--turn-deg", type=float, default=d.turn_deg)
    ap.add_argument("--turns", choices=TURNS, default=d.turns,
                    help="turn directions at waypoints j and j+1")
    ap.add_argument("--followers", type=int, default=d.followers)
    ap.add_argument("--hfov-deg", type=float, default=d.hfov_deg)
    ap.add_argument("--radio", default=d.radio)
    ap.add_argument("--livery", choices=("tinted", "band"), default=d.livery)
    ap.add_argument("--legs", type=float, nargs=3, default=list(d.legs_m),
                    metavar=("START_J", "J_J1", "J1_GOAL"))
    ap.add_argument("--cruise", type=float, default=d.cruise)
    ap.add_argument("--reaction-delay", type=float, default=d.reaction_delay_s)
    ap.add_argument("--turn-slowdown", type=float, default=d.turn_slowdown_rad,
                    help="rad of heading error at which the pilot's forward stick reaches 0")
    ap.add_argument("--arrive-radius", type=float, default=d.arrive_radius_m,
                    help="m: the pilot (and the metrics) count a waypoint reached within this")
    ap.add_argument("--room", choices=sorted(ROOM_PRESETS), default=d.room,
                    help="the room the course is centred in (lab: 12 x 8 x 3 m, the paper's "
                         "size; hall: 30 x 20 x 6 m)")
    ap.add_argument("--handover-brake", type=float, default=d.handover_brake_per_m_s,
                    metavar="STICK_PER_M_S",
                    help="the automatic handover brakes the old leader's forward speed (the "
                         "layout's) by this reverse stick per m/s, at most 0.45 (0: off, the "
                         "default; docs/experiment.md)")
    ap.add_argument("--handover-torque", type=float, default=d.handover_torque_nm,
                    metavar="N_M",
                    help="the automatic handover's yaw torque at full stick (0: the swarm "
                         "file's, 0.018 N.m, the airframe's whole differential thrust; the "
                         "operator stick has 0.012; docs/experiment.md)")
    return ap


def variant_from(args) -> Variant:
    return Variant(turn_deg=args.turn_deg, turns=args.turns, followers=args.followers,
                   hfov_deg=args.hfov_deg, radio=args.radio, livery=args.livery,
                   legs_m=tuple(args.legs), cruise=args.cruise,
                   reaction_delay_s=args.reaction_delay, turn_slowdown_rad=args.turn_slowdown,
                   arrive_radius_m=args.arrive_radius, room=args.room,
                   handover_brake_per_m_s=args.handover_brake,
                   handover_torque_nm=args.handover_torque)


def main(argv: Iterable[str] | None = None) -> int:
    args = build_parser().parse_args(None if argv is None else list(argv))
    if args.merge:
        summ = merge(args.merge, Path(args.out))
        for name, row in summ["conditions"].items():
            lo, hi = row["rate_ci95"]
            ar = row["area_rmse_m2"]
            print(f"{name:<10}{row['completed']:>5}/{row['trials']:<5}{row['rate'] * 100:>6.0f}% "
                  f"[{lo * 100:3.0f}, {hi * 100:3.0f}]%  area RMSE {ar['mean']:.2f} "
                  f"[{ar['ci95'][0]:.2f}, {ar['ci95'][1]:.2f}] m^2")
        return 0
    v = variant_from(args)
    if args.trials < 1 or not 1 <= v.followers <= 11:
        print("blimp-sitl experiment: --trials >= 1 and --followers in 1..11", file=sys.stderr)
        return 2
    if not (math.isfinite(v.handover_brake_per_m_s) and v.handover_brake_per_m_s >= 0.0):
        print("blimp-sitl experiment: --handover-brake must be >= 0 (0: off)", file=sys.stderr)
        return 2
    if not (math.isfinite(v.handover_torque_nm) and v.handover_torque_nm >= 0.0):
        print("blimp-sitl experiment: --handover-torque must be >= 0 (0: the swarm file's)",
              file=sys.stderr)
        return 2
    specs = specs_for(args.trials, args.seed, args.switch, v)
    try:
        c = course(v)
        for spec in specs:              # every seed's formation placed before any trial runs
            initial_formation(c, v.followers, _formation_rng(spec.seed), **_room_size(v))
    except ValueError as exc:
        print(f"blimp-sitl experiment: {exc}", file=sys.stderr)
        return 2
    if args.tlog:
        specs = [replace(s, record_dir=str(Path(args.out))) for s in specs]
    where = (f"cluster {args.cluster}" if args.cluster
             else f"{args.jobs or os.cpu_count()} processes")
    print(f"blimp-sitl experiment: {len(specs)} trials ({v.label()}), {where}", file=sys.stderr)
    wall0 = time.monotonic()
    results = run_many(specs, jobs=args.jobs or None, cluster=args.cluster)
    wall = time.monotonic() - wall0
    out = Path(args.out)
    write_outputs(results, out, args.plots)
    print(table(results))
    print(f"{len(results)} trials in {wall:.0f} s wall ({len(results) / wall * 60:.1f} "
          f"trials/min); results in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
