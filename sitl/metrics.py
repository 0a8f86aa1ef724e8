"""Metrics of the paper's experiment (Table I; docs/experiment.md defines each one in words):
completed, average triangle area, area RMSE against the pre-turn formation, follower distance
error, time without sight of the leader. Pure functions over arrays of a recorded trajectory
(time, positions, leader, whom each blimp follows, camera-track validity), so that a ground-truth
log can be scored the same way as an in-process trial. Ground truth is for scoring only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# ---- the stated tolerances (docs/experiment.md, "Completed") ---------------------------------
DROPOUT_TOLERANCE_S = 2.0     # a follower may lack a valid camera track this long at a time
REACQUIRE_S = 15.0            # after a leader change, a blimp may take this long to find it
REACQUIRE_START_S = 1.0       # a gap that starts this soon after a change is a re-acquisition
ACQUIRE_S = 15.0              # the formation must first hold every track within this time
GOAL_RADIUS_M = 3.0           # at the end every blimp is within this of the goal (horizontal),
                              # or, following a follower (a follow tree), of whom it follows
ARRIVE_RADIUS_M = 0.6         # the leader "reaches" a waypoint within this (the pilot's radius)
BEFORE_TURN_S = 6.0           # the pre-turn reference window: this long before waypoint j


@dataclass(frozen=True)
class Trajectory:
    """A recorded trial, sampled at the ground station's control rate.
    t_s (T,); pos_m (T, N, 2) world north, east of each blimp's centre of buoyancy;
    leader (T,) sysid; follows (T, N) sysid each blimp follows (0 for the leader);
    valid (T, N) bool, the blimp has a valid camera track of whom it follows (True for the
    leader); true_d_m (T, N) true camera-to-target distance (NaN for the leader);
    order: the sysids of the N columns (swarm order)."""
    t_s: np.ndarray
    pos_m: np.ndarray
    leader: np.ndarray
    follows: np.ndarray
    valid: np.ndarray
    true_d_m: np.ndarray
    order: tuple[int, ...]


# ---- geometry --------------------------------------------------------------------------------

def triangle_area(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Area [m^2] of triangles with vertices a, b, c (..., 2): |cross(b - a, c - a)| / 2."""
    u, v = b - a, c - a
    return 0.5 * np.abs(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def formation_area(pos_m: np.ndarray) -> np.ndarray:
    """(T,) area of the formation: the triangle of the three blimps (paper Table I), or for
    N > 3 the mean over the triangles of consecutive blimps in swarm order (k, k+1, k+2);
    NaN for fewer than three blimps."""
    n = pos_m.shape[1]
    if n < 3:
        return np.full(pos_m.shape[0], math.nan)
    tri = [triangle_area(pos_m[:, k], pos_m[:, k + 1], pos_m[:, k + 2]) for k in range(n - 2)]
    return np.mean(tri, axis=0)


def camera_distance_m(north_m: float, east_m: float, yaw_rad: float, target_north_m: float,
                      target_east_m: float, camera_x_m: float) -> float:
    """True horizontal distance [m] from a blimp's nose camera (camera_x_m ahead of its centre of
    buoyancy, heading yaw_rad) to the centre of the blimp it follows: the metrics' true_d_m."""
    cam_n = north_m + camera_x_m * math.cos(yaw_rad)
    cam_e = east_m + camera_x_m * math.sin(yaw_rad)
    return math.hypot(target_north_m - cam_n, target_east_m - cam_e)


def target_bearing(pos_m: np.ndarray, yaw_rad: np.ndarray, follows: np.ndarray,
                   order: tuple[int, ...], camera_x_m: float = 0.41) -> np.ndarray:
    """(T, N) true bearing [rad] of whom each blimp follows, from its nose camera (positive to the
    right, as psi of eq 3); NaN for the leader. Compare with half the field of view."""
    col = {s: k for k, s in enumerate(order)}
    out = np.full(follows.shape, math.nan)
    for k in range(len(order)):
        cam = pos_m[:, k] + camera_x_m * np.column_stack([np.cos(yaw_rad[:, k]),
                                                          np.sin(yaw_rad[:, k])])
        for target in np.unique(follows[:, k]):
            if target == 0:
                continue
            rows = follows[:, k] == target
            d = pos_m[rows, col[int(target)]] - cam[rows]
            b = np.arctan2(d[:, 1], d[:, 0]) - yaw_rad[rows, k]
            out[rows, k] = (b + math.pi) % (2 * math.pi) - math.pi
    return out


HULL_SEMI_AXES_M = (0.4, 0.2)   # the envelope's half length and half diameter (sitl/params.py)


def tree_depth(follows: np.ndarray, order: tuple[int, ...]) -> np.ndarray:
    """(T, N) how many links from each blimp to the leader through whom it follows (0 for the
    leader, 1 for its followers, 2 for theirs ...); -1 where the chain does not reach a blimp
    that follows nobody within N links (a cycle, or a target outside the swarm)."""
    col = {s: k for k, s in enumerate(order)}
    out = np.full(follows.shape, -1, dtype=int)
    for i, row in enumerate(follows):
        for k in range(len(order)):
            hops, b = 0, k
            while row[b] != 0 and hops <= len(order) and int(row[b]) in col:
                b, hops = col[int(row[b])], hops + 1
            if row[b] == 0:
                out[i, k] = hops
    return out


def slot_error_m(pos_m: np.ndarray, yaw_rad: np.ndarray, follows: np.ndarray,
                 order: tuple[int, ...], slot_range_m: np.ndarray, slot_bearing_rad: np.ndarray,
                 camera_x_m: float = 0.41) -> np.ndarray:
    """(T, N) true distance [m] of each follower's centre from its slot: the slot (range r,
    bearing b of whom it follows, as its camera sees it flying that blimp's heading;
    groundstation/formation.py Slot) placed at whom it follows, true pose: centre - (a + r cos b)
    ahead - r sin b to the right (a: camera_x_m). NaN for the leader and where no slot is given
    (slot_range_m NaN)."""
    col = {s: k for k, s in enumerate(order)}
    out = np.full(follows.shape, math.nan)
    for k in range(len(order)):
        for target in np.unique(follows[:, k]):
            if target == 0 or int(target) not in col:
                continue
            rows = (follows[:, k] == target) & np.isfinite(slot_range_m[:, k])
            j = col[int(target)]
            r, b, h = slot_range_m[rows, k], slot_bearing_rad[rows, k], yaw_rad[rows, j]
            back, left = camera_x_m + r * np.cos(b), r * np.sin(b)
            # ahead (cos h, sin h), right (-sin h, cos h) in (north, east)
            want = pos_m[rows, j] - np.column_stack([back * np.cos(h) - left * np.sin(h),
                                                     back * np.sin(h) + left * np.cos(h)])
            out[rows, k] = np.hypot(*(pos_m[rows, k] - want).T)
    return out


def _stretched_body(p: np.ndarray, centre: np.ndarray, yaw: np.ndarray,
                    stretch: float) -> np.ndarray:
    """(T, 2) points p (north, east) relative to centre in the body frame of heading yaw
    (ahead, right), the right axis multiplied by stretch."""
    c, s = np.cos(yaw), np.sin(yaw)
    q = p - centre
    return np.column_stack([c * q[:, 0] + s * q[:, 1], (-s * q[:, 0] + c * q[:, 1]) * stretch])


def sight_blocked(pos_m: np.ndarray, yaw_rad: np.ndarray, follows: np.ndarray,
                  order: tuple[int, ...], camera_x_m: float = 0.41,
                  semi_axes_m: tuple[float, float] = HULL_SEMI_AXES_M) -> np.ndarray:
    """(T, N) True where the straight line from a blimp's nose camera to the centre of whom it
    follows passes through a third blimp's hull, seen from above (its horizontal ellipse:
    semi-axes a along its heading, b across; heights ignored, so it counts a blimp above or
    below the line too). False for the leader."""
    a, b = semi_axes_m
    col = {s: k for k, s in enumerate(order)}
    out = np.zeros(follows.shape, dtype=bool)
    n = len(order)
    for k in range(n):
        cam = pos_m[:, k] + camera_x_m * np.column_stack([np.cos(yaw_rad[:, k]),
                                                          np.sin(yaw_rad[:, k])])
        tgt_col = np.array([col.get(int(t), -1) for t in follows[:, k]])
        has = tgt_col >= 0
        tgt = np.where(has[:, None], pos_m[np.arange(len(tgt_col)), np.maximum(tgt_col, 0)],
                       cam)
        for j in range(n):
            if j == k:
                continue
            # the segment in j's body frame, its across axis stretched by a / b: the ellipse
            # becomes the circle of radius a about the origin
            q0 = _stretched_body(cam, pos_m[:, j], yaw_rad[:, j], a / b)
            d = _stretched_body(tgt, pos_m[:, j], yaw_rad[:, j], a / b) - q0
            t = np.clip(-np.sum(q0 * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12),
                        0.0, 1.0)
            miss = np.hypot(*(q0 + t[:, None] * d).T)
            out[:, k] |= has & (tgt_col != j) & (miss <= a)
    return out


def rmse(values: np.ndarray, reference: float) -> float:
    """sqrt(mean((values - reference)^2)), NaN for no values."""
    v = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean((v - reference) ** 2))) if v.size else math.nan


def sample_durations(t_s: np.ndarray) -> np.ndarray:
    """How long each sample stands for: the step to the next one (the last: the median step)."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        return np.zeros(t.size)
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


# ---- events ----------------------------------------------------------------------------------

def waypoint_times(t_s: np.ndarray, pos_m: np.ndarray, leader: np.ndarray, order: tuple[int, ...],
                   waypoints_ne: list[tuple[float, float]],
                   radius_m: float = ARRIVE_RADIUS_M) -> list[float]:
    """The first time the blimp leading at that moment is within radius_m of each waypoint in
    turn (NaN for a waypoint never reached, and for every one after it)."""
    col = {s: k for k, s in enumerate(order)}
    lead_pos = pos_m[np.arange(len(t_s)), [col[int(s)] for s in leader]]
    times: list[float] = []
    k0 = 0
    for wp in waypoints_ne:
        if k0 >= len(t_s):
            times.append(math.nan)
            continue
        d = np.hypot(lead_pos[k0:, 0] - wp[0], lead_pos[k0:, 1] - wp[1])
        hit = np.flatnonzero(d < radius_m)
        if hit.size == 0:
            times.append(math.nan)
            k0 = len(t_s)
        else:
            k0 += int(hit[0])
            times.append(float(t_s[k0]))
    return times


def leader_changes(t_s: np.ndarray, leader: np.ndarray) -> list[tuple[float, int, int]]:
    """(time, old, new) for each sample where the leader differs from the previous one."""
    idx = np.flatnonzero(leader[1:] != leader[:-1]) + 1
    return [(float(t_s[k]), int(leader[k - 1]), int(leader[k])) for k in idx]


@dataclass(frozen=True)
class Gap:
    """A stretch during which a non-leader had no valid camera track of whom it follows."""
    sysid: int
    start_s: float
    end_s: float          # time of the first sample with the track back (or the trial's end)
    reacquire: bool       # it started right after a leader change (designed search)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def sight_gaps(traj: Trajectory, after_s: float = -math.inf) -> list[Gap]:
    """Every gap of every blimp while it does not lead, from after_s on. A gap ends at the first
    sample with a valid track, or at the end of the trial (end = last time + one step), or when
    the blimp becomes the leader."""
    t = traj.t_s
    dur = sample_durations(t)
    changes = [c[0] for c in leader_changes(t, traj.leader)]
    gaps: list[Gap] = []
    for col, sysid in enumerate(traj.order):
        blind = (traj.leader != sysid) & ~traj.valid[:, col] & (t >= after_s)
        k, n = 0, len(t)
        while k < n:
            if not blind[k]:
                k += 1
                continue
            start = k
            while k < n and blind[k]:
                k += 1
            end_s = float(t[k]) if k < n else float(t[-1] + dur[-1])
            t0 = float(t[start])
            re = any(0.0 <= t0 - c <= REACQUIRE_START_S for c in changes)
            gaps.append(Gap(sysid, t0, end_s, re))
    return gaps


def acquired_time(traj: Trajectory) -> float:
    """The first time every non-leader holds a valid track (NaN if never)."""
    ok = np.all(traj.valid | (traj.follows == 0), axis=1)
    hit = np.flatnonzero(ok)
    return float(traj.t_s[hit[0]]) if hit.size else math.nan


# ---- the scores --------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrialMetrics:
    completed: bool
    why_not: str                 # "" when completed, else the first reason
    acquired_s: float            # the formation first held every track
    waypoint_s: tuple[float, ...]  # the leader reached waypoint j, j+1, the goal (NaN: never)
    average_area_m2: float       # mean formation area over the evaluation window
    reference_area_m2: float     # mean area in the BEFORE_TURN_S before waypoint j
    area_rmse_m2: float          # RMSE of the area against reference_area_m2, same window
    area_std_m2: float           # RMSE of the area against its own window mean
    distance_error_rms_m: float  # RMS(true distance - d_setpoint) over followers, window
    distance_error_mean_m: float  # mean |true distance - d_setpoint|
    blind_s: float               # total time followers were without a valid track, window
    longest_gap_s: float         # longest gap that is not a re-acquisition
    longest_reacquire_s: float   # longest re-acquisition after a leader change
    switches: int                # leader changes
    end_goal_distance_m: float   # farthest blimp from the goal at the end
    end_formation_m: float       # the largest end_reach_m: criterion (5) holds when <= the bound

    def as_dict(self) -> dict:
        d = asdict(self)
        d["waypoint_s"] = list(self.waypoint_s)
        return d


def end_reach_m(pos_m: np.ndarray, follows: np.ndarray, order: tuple[int, ...],
                goal_ne: tuple[float, float]) -> np.ndarray:
    """(N,) what criterion (5) bounds for each blimp at one sample (pos_m (N, 2), follows (N,)):
    its horizontal distance from the goal; for a blimp that follows a follower (depth 2 or more
    of a follow tree, tree_depth) the lesser of that and its distance from whom it follows,
    which is bounded in turn. Without a tree (every follower on the leader) it is the distance
    from the goal alone: the criterion of three and four blimps, unchanged. A chain of the tree
    stands a link (about 1.9 m) behind its parent by design, so its end may not reach the goal's
    3 m; what the criterion asks of it, as the paper's "no separation from the formation",
    is that it is still with whom it follows."""
    goal = np.asarray(goal_ne, dtype=float)
    out = np.hypot(pos_m[:, 0] - goal[0], pos_m[:, 1] - goal[1])
    depth = tree_depth(follows[None, :], order)[0]
    col = {s: k for k, s in enumerate(order)}
    for k in range(len(order)):
        if depth[k] >= 2:
            p = col[int(follows[k])]
            out[k] = min(out[k], float(np.hypot(*(pos_m[k] - pos_m[p]))))
    return out


def evaluate(traj: Trajectory, waypoints_ne: list[tuple[float, float]], d_setpoint_m: float,
             dropout_tolerance_s: float = DROPOUT_TOLERANCE_S,
             reacquire_s: float = REACQUIRE_S, acquire_s: float = ACQUIRE_S,
             goal_radius_m: float = GOAL_RADIUS_M, before_s: float = BEFORE_TURN_S,
             arrive_radius_m: float = ARRIVE_RADIUS_M) -> TrialMetrics:
    """All metrics of one trial. waypoints_ne: [waypoint j, waypoint j+1, ..., goal].
    Evaluation window: from (t_j - before_s) to the end of the trial, where t_j is the time the
    leader reached waypoint j (from the acquisition time if it never did)."""
    t = traj.t_s
    acq = acquired_time(traj)
    wps = waypoint_times(t, traj.pos_m, traj.leader, traj.order, waypoints_ne, arrive_radius_m)
    t_j = wps[0]
    start_ref = (t_j if math.isfinite(t_j) else t[-1]) - before_s
    if math.isfinite(acq):
        start_ref = max(start_ref, acq)
    win = t >= start_ref
    ref_win = win & (t < t_j) if math.isfinite(t_j) else win
    area = formation_area(traj.pos_m)
    ref = float(np.mean(area[ref_win])) if np.any(ref_win) else math.nan
    avg = float(np.mean(area[win])) if np.any(win) else math.nan
    a_rmse = rmse(area[win], ref)
    a_std = rmse(area[win], avg)
    follower = (traj.follows != 0)
    errs = (traj.true_d_m - d_setpoint_m)[win[:, None] & follower]
    errs = errs[np.isfinite(errs)]
    d_rms = float(np.sqrt(np.mean(errs ** 2))) if errs.size else math.nan
    d_mean = float(np.mean(np.abs(errs))) if errs.size else math.nan
    after = acq if math.isfinite(acq) else math.inf
    gaps = [g for g in sight_gaps(traj, after)]
    dur = sample_durations(t)
    blind_mask = follower & ~traj.valid & (t >= after)[:, None]
    blind_s = float(np.sum(dur[:, None] * blind_mask))
    plain = [g.duration_s for g in gaps if not g.reacquire]
    reacq = [g.duration_s for g in gaps if g.reacquire]
    longest = max(plain, default=0.0)
    longest_re = max(reacq, default=0.0)
    end_pos = traj.pos_m[-1]
    goal = np.asarray(waypoints_ne[-1], dtype=float)
    end_goal = float(np.max(np.hypot(end_pos[:, 0] - goal[0], end_pos[:, 1] - goal[1])))
    reach = end_reach_m(end_pos, traj.follows[-1], traj.order, waypoints_ne[-1])
    end_formation = float(np.max(reach))
    last_ok = bool(np.all(traj.valid[-1] | (traj.follows[-1] == 0)))
    why = ""
    if not math.isfinite(acq) or acq - t[0] > acquire_s:
        why = f"the formation did not hold every track within {acquire_s:.0f} s"
    elif longest > dropout_tolerance_s:
        g = max((g for g in gaps if not g.reacquire), key=lambda g: g.duration_s)
        why = (f"blimp {g.sysid} lost its leader for {g.duration_s:.1f} s at {g.start_s:.1f} s "
               f"(tolerance {dropout_tolerance_s:.1f} s)")
    elif longest_re > reacquire_s:
        g = max((g for g in gaps if g.reacquire), key=lambda g: g.duration_s)
        why = (f"blimp {g.sysid} took {g.duration_s:.1f} s to find its new leader "
               f"(bound {reacquire_s:.0f} s)")
    elif not math.isfinite(wps[-1]):
        why = "the leader did not reach the goal"
    elif end_formation > goal_radius_m:
        k = int(np.argmax(reach))
        to_goal = float(np.hypot(*(end_pos[k] - goal)))
        if reach[k] < to_goal:     # a blimp of a follow tree, nearer whom it follows
            why = (f"blimp {traj.order[k]} ended {to_goal:.1f} m from the goal and "
                   f"{reach[k]:.1f} m from blimp {int(traj.follows[-1][k])}, whom it follows "
                   f"(bound {goal_radius_m:.1f} m)")
        else:
            why = f"a blimp ended {end_formation:.1f} m from the goal (bound {goal_radius_m:.1f} m)"
    elif not last_ok:
        why = "a follower had no valid track of its leader at the end"
    return TrialMetrics(why == "", why, acq, tuple(wps), avg, ref, a_rmse, a_std, d_rms, d_mean,
                        blind_s, longest, longest_re, len(leader_changes(t, traj.leader)),
                        end_goal, end_formation)


# ---- the swarm layout against truth (docs/experiment.md "Layout error") ----------------------

LAYOUT_NEAR_M = 2.5        # the position error counts blimps this near an observer (issue 15)


@dataclass(frozen=True)
class LayoutScore:
    """The ground station's swarm layout scored against truth over a trial's non-leader
    samples from `after_s` on: share of samples the layout had the blimp observable; position
    RMS [m] over the observable samples within LAYOUT_NEAR_M of a blimp that sees it or that
    it sees; relative-heading RMS [deg] over the observable samples; the first time [s] at
    which every blimp then not leading was observable (NaN: never); the share of the samples of
    a follower flying its slot in which it fell back to the paper's distance/bearing law."""
    observable_share: float
    position_rms_m: float
    heading_rms_deg: float
    observable_s: float
    fallback_share: float


def layout_score(t_s: np.ndarray, non_leader: np.ndarray, observable: np.ndarray,
                 near: np.ndarray, position_error_m: np.ndarray, heading_error_rad: np.ndarray,
                 slot_mode: np.ndarray, after_s: float = -math.inf) -> LayoutScore:
    """Arrays (T, N) but t_s (T,); slot_mode holds the formation's mode per sample ("" where
    the blimp flew no slot)."""
    inside = non_leader & (np.asarray(t_s) >= after_s)[:, None]
    obs = inside & observable
    share = float(obs.sum() / inside.sum()) if inside.any() else math.nan
    pos = position_error_m[obs & near]
    head = heading_error_rad[obs]
    pos_rms = float(np.sqrt(np.mean(pos ** 2))) if pos.size else math.nan
    head_rms = float(np.degrees(np.sqrt(np.mean(head ** 2)))) if head.size else math.nan
    every = np.all(observable | ~non_leader, axis=1) & non_leader.any(axis=1)
    obs_s = float(t_s[np.flatnonzero(every)[0]]) if every.any() else math.nan
    flying = inside & (slot_mode != "")
    fallback = float((flying & (slot_mode == "fallback")).sum() / flying.sum()) \
        if flying.any() else math.nan
    return LayoutScore(share, pos_rms, head_rms, obs_s, fallback)


# ---- statistics over trials --------------------------------------------------------------------

def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


# Two-sided 97.5% quantiles of Student's t for 1..30 degrees of freedom (then normal).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def mean_interval(values) -> tuple[float, float, float]:
    """(mean, low, high): 95% t interval of the mean of the finite values (NaNs for none; the
    interval collapses to the mean for one value)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(v))
    if v.size == 1:
        return m, m, m
    q = _T975[v.size - 2] if v.size - 1 <= len(_T975) else 1.959963984540054
    half = q * float(np.std(v, ddof=1)) / math.sqrt(v.size)
    return m, m - half, m + half
