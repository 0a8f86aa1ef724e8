"""Follower control, paper eqs (4)-(8), run on the ground station for each follower:
eq (5) distance -> closing speed v_h, eq (6) speed -> pitch target, eq (8) bearing -> yaw torque;
eq (7) (height -> vertical force) runs onboard from the laser altimeter, so we send its setpoint.
The forward-force feed-forward inverts eq (4) (see docs/groundstation.md). PIDs are pure steps
(state, gains, setpoint, measurement, dt): output limits, anti-windup, derivative on measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mavlink_dialect
from groundstation.config import Formation, Gains, PidGains
from groundstation.estimate import TrackEstimate


@dataclass(frozen=True)
class PidState:
    integral: float = 0.0                 # ki * integral of the error, in output units
    last_measurement: float | None = None
    derivative: float = 0.0               # filtered d(error)/dt from the measurement


def pid_step(state: PidState, g: PidGains, setpoint: float, measurement: float,
             dt_s: float) -> tuple[PidState, float]:
    """One PID step. error = setpoint - measurement (reverse acting) or measurement - setpoint
    (direct acting). The derivative acts on the measurement only (no kick on a setpoint step),
    low-pass filtered. Anti-windup: the integral is bounded and stops growing while the output
    is saturated in the same direction (conditional integration)."""
    sign = 1.0 if g.direct_acting else -1.0
    error = sign * (measurement - setpoint)
    if not math.isfinite(error) or dt_s <= 0.0:
        return state, _clamp(state.integral, g.out_min, g.out_max)
    derivative = state.derivative
    if state.last_measurement is not None:
        raw = sign * (measurement - state.last_measurement) / dt_s
        alpha = dt_s / (g.derivative_tau_s + dt_s) if g.derivative_tau_s > 0 else 1.0
        derivative += alpha * (raw - derivative)
    unsat = g.kp * error + state.integral + g.kd * derivative
    integral = state.integral
    candidate = _clamp(integral + g.ki * error * dt_s, -g.integral_limit, g.integral_limit)
    pushing_high = unsat >= g.out_max and candidate > integral
    pushing_low = unsat <= g.out_min and candidate < integral
    if not (pushing_high or pushing_low):
        integral = candidate
    output = _clamp(g.kp * error + integral + g.kd * derivative, g.out_min, g.out_max)
    return PidState(integral, measurement, derivative), output


def _clamp(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


# BLIMP_SETPOINT_MODE of the dialect (HOLD, OPERATOR, FOLLOWER)
SetpointMode = mavlink_dialect.int_enum("BLIMP_SETPOINT_MODE", "SetpointMode", __name__)


@dataclass(frozen=True)
class Setpoint:
    """What one BLIMP_SETPOINT carries (units as in blimp.xml; body FRD)."""
    target_sysid: int
    mode: SetpointMode
    force_x_n: float = 0.0
    force_z_n: float = 0.0
    torque_z_nm: float = 0.0
    pitch_rad: float = 0.0
    height_m: float = 0.0

    def finite(self) -> Setpoint:
        """Never send NaN/Inf (the firmware refuses them, then times out): a setpoint with a
        non-finite field becomes HOLD (hold the current height), never a made-up 0 that would
        send the blimp to the floor."""
        fields_ = (self.force_x_n, self.force_z_n, self.torque_z_nm, self.pitch_rad,
                   self.height_m)
        return self if all(math.isfinite(v) for v in fields_) else hold_setpoint(self.target_sysid)


@dataclass(frozen=True)
class FollowerState:
    distance: PidState = PidState()
    speed: PidState = PidState()
    yaw: PidState = PidState()
    v_h_cmd_m_s: float = 0.0       # last output of eq (5), for logs and the UI


@dataclass(frozen=True)
class FollowerInputs:
    track: TrackEstimate | None     # the leader as this follower's camera estimates it
    own_height_m: float | None      # from BLIMP_STATE (laser altimeter KF)
    own_pitch_rad: float = 0.0
    leader_height_m: float | None = None  # the leader's own BLIMP_STATE, when fresh
    # the forward force [N] fed forward from whom it follows: the force that blimp was sent,
    # along this follower's nose (Formation.thrust_feed_forward); the same airframe at the
    # same force flies the same speed, so the speed loop only corrects
    leader_force_n: float = 0.0


def height_target(inp: FollowerInputs, formation: Formation) -> float:
    """Setpoint of eq (7): the leader's height (its altimeter) plus the formation offset; else
    our height corrected by the camera's vertical offset (y of eq 2, positive below); else the
    formation's default height."""
    if inp.leader_height_m is not None and math.isfinite(inp.leader_height_m):
        return inp.leader_height_m + formation.height_offset_m
    if inp.own_height_m is not None and inp.track is not None and inp.track.valid:
        return inp.own_height_m - inp.track.vertical_offset_m + formation.height_offset_m
    return formation.height_m + formation.height_offset_m


def follower_step(state: FollowerState, gains: Gains, formation: Formation, sysid: int,
                  inp: FollowerInputs, dt_s: float, psi_setpoint_rad: float | None = None,
                  d_setpoint_m: float | None = None) -> tuple[FollowerState, Setpoint]:
    """Eqs (5), (6), (8) with the eq (4) feed-forward, for a follower that sees its leader, at
    the formation's d_setpoint and psi_setpoint or the slot's (formation.py) where given.
    Sign conventions: d > d_setpoint -> positive closing speed -> nose up pitch target and
    forward force; leader to the right (psi > 0) -> positive torque (nose right, FRD)."""
    track = inp.track
    if track is None or not track.valid:
        raise ValueError("follower_step needs a valid track; search instead")
    psi_set = formation.psi_setpoint_rad if psi_setpoint_rad is None else psi_setpoint_rad
    d_set = formation.d_setpoint_m if d_setpoint_m is None else d_setpoint_m
    if not track.distance_sigma_m <= formation.range_sigma_max_m:
        # bearing only (clipped detections): turn toward it, no forward drive, loops held
        yaw, torque = pid_step(state.yaw, gains.yaw, psi_set, track.bearing_rad, dt_s)
        new = FollowerState(state.distance, state.speed, yaw, 0.0)
        return new, Setpoint(sysid, SetpointMode.FOLLOWER, torque_z_nm=torque,
                             height_m=height_target(inp, formation)).finite()
    # eq (5): closing speed demand from the distance error (direct acting: too far -> close in)
    dist, v_cmd = pid_step(state.distance, gains.distance, d_set, track.distance_m, dt_s)
    # eq (6): v_h,current is the camera's closing speed -d' (no velocity sensor): the loops
    # regulate the motion relative to the leader; the integral carries the leader's speed
    closing_m_s = -track.range_rate_m_s
    speed, pitch = pid_step(state.speed, gains.speed, v_cmd, closing_m_s, dt_s)
    # eq (8): bearing to yaw torque (psi_setpoint = 0, or the follower's formation slot)
    yaw, torque = pid_step(state.yaw, gains.yaw, psi_set, track.bearing_rad, dt_s)
    edge = formation.edge_guard_rad
    if edge > 0.0 and abs(track.bearing_rad) > edge:
        torque = gains.yaw.out_max if track.bearing_rad > 0.0 else gains.yaw.out_min
    force = _clamp(forward_feed_forward(gains, pitch, v_cmd, inp.own_pitch_rad)
                   + inp.leader_force_n, -gains.force_x_max_n, gains.force_x_max_n)
    new = FollowerState(dist, speed, yaw, v_cmd)
    return new, Setpoint(sysid, SetpointMode.FOLLOWER, force_x_n=force, torque_z_nm=torque,
                         pitch_rad=pitch, height_m=height_target(inp, formation)).finite()


def forward_feed_forward(gains: Gains, pitch_cmd_rad: float, v_cmd_m_s: float,
                         own_pitch_rad: float = 0.0) -> float:
    """Eq (4) inverted: v_h' = cos(theta) (v0' + F_h / m) -> F_h = m v_h' / cos(theta) - m v0'.
    The speed loop's pitch target, as a fraction of its limit, asks for that fraction of the
    acceleration a_max; v0' = -(drag/m) v_h is fed forward at the commanded speed."""
    limit = max(abs(gains.speed.out_max), abs(gains.speed.out_min), 1e-6)
    accel = gains.accel_max_m_s2 * pitch_cmd_rad / limit
    cos_theta = max(math.cos(own_pitch_rad), 0.5)
    force = gains.mass_kg * accel / cos_theta + gains.drag_n_per_m_s * v_cmd_m_s
    return _clamp(force, -gains.force_x_max_n, gains.force_x_max_n)


def search_setpoint(sysid: int, gains: Gains, formation: Formation, height_m: float | None,
                    direction: float, searched_s: float = 0.0,
                    back_away: bool = False, torque_nm: float | None = None) -> Setpoint:
    """SEARCHING: rotate in place (yaw torque toward where the target was last seen), no
    forward force, level pitch, hold height_m (the formation height when None). The caller
    passes a fixed height (the target's, or where the search began), never the blimp's own
    height re-read each step. After searched_s >= search_backoff_after_s, the first
    search_backoff_s of every search_backoff_after_s back away instead (no turning); so does
    back_away (the target is placed too near ahead to be seen whole)."""
    height = height_m if height_m is not None else formation.height_m
    after, span = formation.search_backoff_after_s, formation.search_backoff_s
    if back_away or (searched_s >= after and (searched_s - after) % after < span):
        return Setpoint(sysid, SetpointMode.FOLLOWER, force_x_n=-gains.search_backoff_n,
                        height_m=height).finite()
    torque = math.copysign(gains.search_torque_nm, direction if direction != 0 else 1.0) \
        if torque_nm is None else torque_nm
    return Setpoint(sysid, SetpointMode.FOLLOWER, torque_z_nm=torque, height_m=height).finite()


def hold_setpoint(sysid: int) -> Setpoint:
    return Setpoint(sysid, SetpointMode.HOLD)
