"""The ground station flown in lockstep with the simulator's in-process World (DESIGN.md
contracts 4, 5 and 9): the real groundstation.app.GroundStation, stepped by its own `tick(now)`
with the World's time, so an experiment flies exactly what `blimp-gs fly` flies (links,
heartbeats, the dialect check, arming, reboots, control, roles, logs). Only the byte pipes and
the frames come from the World instead of UDP and MJPEG. Deterministic: time is the World's.
The scripted pilot sees the room (ground truth), as a person would; the control path never does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import mavlink_dialect
from groundstation.app import GroundStation
from groundstation.config import SwarmConfig
from groundstation.control import Setpoint
from groundstation.link import Link
from groundstation.pilot import ManualInput, OperatorSource, Pose
from sitl.metrics import camera_distance_m

# A lockstep session log is stamped with the World's time from this epoch (2026-01-01 00:00 UTC),
# never the wall clock, so the same seed gives the same bytes.
LOG_EPOCH_US = 1_767_225_600 * 10**6


class PipeTransport:
    """A World's byte pipe (`world.link(k)`) with the transport interface Link expects."""

    def __init__(self, pipe: Any):
        self.pipe = pipe

    def recv(self, n: int | None = None) -> bytes:
        return self.pipe.read()

    def write(self, buf: bytes) -> int:
        return self.pipe.write(bytes(buf))

    def close(self) -> None:
        pass


class WorldCamera:
    """Blimp k's camera in the World as the ground station reads a camera: `latest()` ->
    (sequence, capture time in the World's clock [s], BGR frame or None while the camera is
    stopped), or None before the first frame or without cameras."""

    opened = True

    def __init__(self, world: Any, k: int):
        self.world, self.k = world, k

    def latest(self) -> tuple[int, float, np.ndarray | None] | None:
        if self.world.cameras is None or self.world.frame_time_us < 0:
            return None
        frame, t_us = self.world.camera_frame(self.k)
        return t_us, t_us * 1e-6, frame


def world_links(world: Any, cfg: SwarmConfig,
                transport: Callable[[Any, int], Any] | None = None) -> dict[int, Link]:
    """One Link per blimp over the World's radio pipes, opened at the World's time. A link
    reopened after a silence gets the same pipe again, as a real radio would.
    `transport(pipe, sysid)` may wrap each pipe (a tap between the two, as a proxy would)."""
    dialect = mavlink_dialect.load()
    wrap = transport or (lambda pipe, sysid: PipeTransport(pipe))
    links = {}
    for b in cfg.blimps:
        tr = wrap(world.link(b.sysid), b.sysid)
        link = Link(f"world:{b.sysid}", b.sysid, cfg.gcs_sysid, cfg.signing_key,
                    dialect=dialect, opener=lambda url, gcs, tr=tr: tr)
        link.open(0.0)                 # session time 0: the ground station starts now
        links[b.sysid] = link
    return links


def truth_pose(world: Any, sysid: int) -> Pose:
    """What the operator sees of blimp sysid in the room (world NED, origin at a floor
    corner: height = -z)."""
    p = world.pose(sysid)
    pos, vel, rate = p["position_m"], p["velocity_m_s"], p["rate_rad_s"]
    return Pose(float(pos[0]), float(pos[1]), float(-pos[2]), float(p["yaw_rad"]),
                float(rate[2]), float(-vel[2]))


@dataclass
class Sample:
    """One control step of a lockstep run, for metrics."""
    t_s: float
    leader: int
    roles: dict[int, int]
    follows: dict[int, int]
    valid: dict[int, bool]             # follower -> its track of whom it follows is valid
    estimated_m: dict[int, float]      # follower -> estimated distance to whom it follows
    true_m: dict[int, float]           # follower -> true camera-to-centre distance
    positions: dict[int, tuple[float, float, float]] = field(default_factory=dict)


class LockstepSession:
    """`session.run(seconds)` flies `world` with a real GroundStation in one process: each tick
    the World advances by tick_s and the ground station's tick() runs at the World's time.
    `arm`: as `blimp-gs fly --arm`. `log`: an app.SessionLog (the caller closes it), stamped with
    the World's time. `transport(pipe, sysid)` may wrap each radio pipe; `links` replace them
    (e.g. a serial Link to a pty). `samplers` run after
    each control step with (now, the poses the operator saw); `samples` holds a Sample per
    control step."""

    def __init__(self, world: Any, cfg: SwarmConfig, operator: OperatorSource | None = None,
                 tick_s: float = 0.01, arm: bool = True, log: Any = None,
                 transport: Callable[[Any, int], Any] | None = None, cameras: bool = True,
                 links: dict[int, Link] | None = None):
        self.world = world
        self.cfg = cfg
        self.tick_s = tick_s
        self._poses: dict[int, Pose] = {}
        # after each World step, before the ground station's tick (e.g. a pty bridge's pump)
        self.pumps: list[Callable[[], None]] = []
        self.gs = GroundStation(
            cfg, operator or ManualInput(),
            links=links if links is not None else world_links(world, cfg, transport),
            cameras={b.sysid: WorldCamera(world, b.sysid) for b in cfg.blimps} if cameras
            else {},
            clock=lambda: world.time_us * 1e-6, arm=arm, log=log,
            # + 0.5 us: SessionLog.packet truncates to whole microseconds; this makes it exact
            log_clock=lambda: (LOG_EPOCH_US + int(world.time_us) + 0.5) * 1e-6,
            console=False, operator_sees=self.poses)
        self.gs.control_hooks.append(self._sample)
        self.samplers: list[Callable[[float, dict[int, Pose]], None]] = []
        self.samples: list[Sample] = []
        self.setpoints: dict[int, Setpoint] = {}

    @property
    def pipeline(self):
        return self.gs.pipeline

    @property
    def links(self) -> dict[int, Link]:
        return self.gs.links

    @property
    def now_s(self) -> float:
        return self.world.time_us * 1e-6

    def poses(self) -> dict[int, Pose]:
        self._poses = {s: truth_pose(self.world, s) for s in self.cfg.order}
        return self._poses

    def tick(self) -> None:
        """One tick: the World advances, then the ground station's whole schedule runs."""
        self.world.step(self.tick_s)
        for pump in self.pumps:
            pump()
        self.gs.tick(self.gs.now())

    def run(self, seconds: float, watch: Callable[[float, GroundStation], None] | None = None,
            until: Callable[[float, GroundStation], bool] | None = None) -> float:
        """Fly `seconds`; `watch(now, gs)` runs after every tick, and `until(now, gs)` ends the
        run early when it returns True. Returns the ground station's time at the end."""
        end = self.now_s + seconds
        while self.now_s < end - 1e-9:
            self.tick()
            now = self.gs.now()
            if watch is not None:
                watch(now, self.gs)
            if until is not None and until(now, self.gs):
                break
        return self.gs.now()

    def _sample(self, now: float, setpoints: dict[int, Setpoint]) -> None:
        self.setpoints = setpoints
        poses = self._poses
        swarm = self.pipeline.swarm
        roles = {s: int(swarm.role(s)) for s in self.cfg.order}
        follows = {s: swarm.follows(s) for s in self.cfg.order}
        valid, est_m, true_m = {}, {}, {}
        cam_x = self.world.params.camera.position_m[0]
        for s in self.cfg.order:
            target = follows[s]
            if target == 0:
                continue
            est = self.pipeline.estimate(s, target, now)
            valid[s] = est is not None and est.valid
            est_m[s] = est.distance_m if est is not None else math.nan
            me, it = poses[s], poses[target]
            true_m[s] = camera_distance_m(me.north_m, me.east_m, me.yaw_rad,
                                          it.north_m, it.east_m, cam_x)
        positions = {s: (p.north_m, p.east_m, p.height_m) for s, p in poses.items()}
        self.samples.append(Sample(now, swarm.leader, roles, follows, valid, est_m, true_m,
                                   positions))
        for sampler in self.samplers:
            sampler(now, poses)


def distance_error_rms(samples: list[Sample], d_setpoint_m: float, after_s: float = 0.0) -> float:
    """RMS of (true camera-to-leader distance - d_setpoint) over followers and samples."""
    errs = [samples_k.true_m[s] - d_setpoint_m for samples_k in samples if samples_k.t_s >= after_s
            for s in samples_k.true_m]
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else math.nan
