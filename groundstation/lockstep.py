"""The ground station stepped in lockstep with the simulator's in-process World (DESIGN.md
contract 4: the same Pipeline and Link classes as a real flight; only the byte pipes and the
frames come from the World instead of UDP and MJPEG). Deterministic: time is the World's.
The scripted pilot sees the room (ground truth), as a person would; the control path never does.
Like GroundStation it flies a blimp only once its AUTOPILOT_VERSION shows our dialect
(app.DialectGate), and it may keep a session log (.tlog) of every packet both ways plus the
estimate records of app.EstimateRecorder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import mavlink_dialect
from groundstation.app import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    DialectGate,
    EstimateRecorder,
    Pipeline,
    telemetry_from_state,
)
from groundstation.config import SwarmConfig
from groundstation.control import Setpoint, hold_setpoint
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


class LockstepSession(DialectGate):
    """`session.run(seconds)` flies `world` with the ground-station pipeline in one process.
    `log`: an app.SessionLog (or anything with `packet(bytes, unix_s)`) that receives every
    packet sent and received and, at every control step, the estimate records; the caller
    closes it."""

    def __init__(self, world: Any, cfg: SwarmConfig, operator: OperatorSource | None = None,
                 tick_s: float = 0.01, arm: bool = True, log: Any = None):
        self.world = world
        self.cfg = cfg
        self.pipeline = Pipeline(cfg)
        self.operator = operator or ManualInput()
        self.tick_s = tick_s
        self.dialect = mavlink_dialect.load()
        self.log = log
        self.estimates = EstimateRecorder(self.dialect, cfg.gcs_sysid) if log is not None \
            else None
        self.links: dict[int, Link] = {}
        for b in cfg.blimps:
            link = Link(f"world:{b.sysid}", b.sysid, cfg.gcs_sysid, cfg.signing_key,
                        dialect=self.dialect,
                        on_bytes=self._log_packet if log is not None else None)
            link.transport = PipeTransport(world.link(b.sysid))
            link.opened_at_s = 0.0
            link.stats.connected = True
            self.links[b.sysid] = link
        # connect-time dialect check (app.DialectGate): sysid -> None (matches) or the mismatch
        # text; AUTOPILOT_VERSION is asked for with every heartbeat until it comes, and a blimp
        # is armed (when `arm`) as soon as it shows our dialect
        self.compat: dict[int, str | None] = {}
        self.arm = arm
        self.control_period_s = 1.0 / cfg.formation.control_rate_hz
        self._next_control = 0.0
        self._next_roles = 0.0
        self._next_heartbeat = 0.0
        self._frame_time_us = -1
        self._setpoint_seq = {b.sysid: 0 for b in cfg.blimps}
        self.samples: list[Sample] = []
        self.setpoints: dict[int, Setpoint] = {}

    @property
    def now_s(self) -> float:
        return self.world.time_us * 1e-6

    def _log_packet(self, data: bytes) -> None:
        # + 0.5 us: SessionLog.packet truncates to whole microseconds; this makes it exact
        self.log.packet(data, (LOG_EPOCH_US + int(self.world.time_us) + 0.5) * 1e-6)

    def send_arm(self, sysid: int, arm: bool) -> None:
        """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM to one blimp (an arm only once it passed
        the dialect check)."""
        if arm and self.refused(sysid):
            return
        self.links[sysid].send(self.dialect.MAVLink_command_long_message(
            sysid, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0))

    def arm_all(self, arm: bool) -> None:
        for sysid in self.links:
            self.send_arm(sysid, arm)

    def poses(self) -> dict[int, Pose]:
        return {s: truth_pose(self.world, s) for s in self.cfg.order}

    def tick(self) -> None:
        """One tick: the world advances; telemetry, frames and (when due) control are done."""
        self.world.step(self.tick_s)
        now = self.now_s
        for sysid, link in self.links.items():
            for msg in link.poll(now):
                if msg.get_srcSystem() != sysid:
                    continue
                kind = msg.get_type()
                if kind == "BLIMP_STATE":
                    self.pipeline.on_telemetry(sysid, telemetry_from_state(msg, now))
                elif kind == "AUTOPILOT_VERSION":
                    was_refused = self.refused(sysid)
                    if self.check_version(sysid, msg) is None and was_refused and self.arm:
                        self.send_arm(sysid, True)
        if self.world.cameras is not None and self.world.frame_time_us != self._frame_time_us:
            self._frame_time_us = self.world.frame_time_us
            t_frame = self._frame_time_us * 1e-6
            for sysid in self.cfg.order:
                frame, _ = self.world.camera_frame(sysid)
                self.pipeline.on_frame(sysid, t_frame, frame)
        if now + 1e-9 >= self._next_control:
            self._next_control += self.control_period_s
            self.control(now)

    def control(self, now: float) -> None:
        poses = self.poses()
        out = self.operator.poll(self.pipeline.operator_view(now, poses))
        self.setpoints = self.pipeline.step(now, out)
        for sysid, sp in self.setpoints.items():
            self._send_setpoint(sysid, sp, now)
        if now >= self._next_roles:
            fields_ = self.pipeline.role_message_fields(int(now * 1000))
            for link in self.links.values():
                link.send(self.dialect.MAVLink_blimp_swarm_role_message(**fields_))
            self._next_roles = now + 0.5
        if now >= self._next_heartbeat:
            for sysid, link in self.links.items():
                if sysid not in self.compat:
                    self.request_version(sysid)
                link.send_heartbeat()
                link.send_ping(now)
            self._next_heartbeat = now + 1.0
        if self.estimates is not None:
            for packet in self.estimates.packets(self.pipeline, now,
                                                 int(self.world.time_us) // 1000):
                self._log_packet(packet)
        self.samples.append(self._sample(now, poses))

    def _send_setpoint(self, sysid: int, sp: Setpoint, now: float) -> None:
        if self.refused(sysid):
            return
        self._setpoint_seq[sysid] = (self._setpoint_seq[sysid] + 1) & 0xFFFF
        self.links[sysid].send(self.dialect.MAVLink_blimp_setpoint_message(
            int(now * 1000) & 0xFFFFFFFF, sysid, 1, int(sp.mode), sp.force_x_n, sp.force_z_n,
            sp.torque_z_nm, sp.pitch_rad, sp.height_m, self._setpoint_seq[sysid]))

    def _sample(self, now: float, poses: dict[int, Pose]) -> Sample:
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
        return Sample(now, swarm.leader, roles, follows, valid, est_m, true_m, positions)

    def run(self, seconds: float) -> list[Sample]:
        end = self.now_s + seconds
        while self.now_s < end - 1e-9:
            self.tick()
        return self.samples

    def hold_all(self) -> None:
        for sysid in self.cfg.order:
            self._send_setpoint(sysid, hold_setpoint(sysid), self.now_s)


def distance_error_rms(samples: list[Sample], d_setpoint_m: float, after_s: float = 0.0) -> float:
    """RMS of (true camera-to-leader distance - d_setpoint) over followers and samples."""
    errs = [samples_k.true_m[s] - d_setpoint_m for samples_k in samples if samples_k.t_s >= after_s
            for s in samples_k.true_m]
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else math.nan
