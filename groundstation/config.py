"""The swarm file: a TOML description of every blimp (link, camera, identity, calibration) and of
the formation and controller gains, validated into typed dataclasses (issue 5, "Build").
Errors name the file, the line and the key. `sitl_config(n)` builds the defaults for a local
`blimp-sitl run --blimps N` (UDP 14560+k, MJPEG 8600+k). Calibration follows paper eq (1).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from blimpspec import identity as identity_table

# Camera contract shared with the simulator: pinhole 320x240, horizontal field of view 70 deg.
DEFAULT_IMAGE_SIZE_PX = (320, 240)
DEFAULT_HFOV_RAD = math.radians(70.0)
# Visual identity contract: the band's vertical extent is the envelope diameter D = 0.4 m.
DEFAULT_L0_M = 0.4
DEFAULT_ENVELOPE_LENGTH_M = 0.8


class ConfigError(ValueError):
    """A swarm-file error: `file:line: key: message`."""

    def __init__(self, file: str, line: int | None, key: str, message: str):
        self.file, self.line, self.key, self.message = file, line, key, message
        where = f"{file}:{line}" if line else file
        super().__init__(f"{where}: {key}: {message}")


@dataclass(frozen=True)
class PidGains:
    """One PID of paper eqs (5)-(8). `direct_acting`: output rises with the measurement (the
    error is measurement - setpoint), as for distance -> speed and bearing -> yaw torque."""
    kp: float
    ki: float = 0.0
    kd: float = 0.0
    out_min: float = -math.inf
    out_max: float = math.inf
    integral_limit: float = math.inf   # bound on ki * integral, in output units
    derivative_tau_s: float = 0.1      # first-order low-pass on the derivative term
    direct_acting: bool = False


@dataclass(frozen=True)
class Gains:
    """Follower loops. distance: eq (5), [m] -> closing speed [m/s]; speed: eq (6),
    [m/s] -> pitch target [rad]; yaw: eq (8), bearing [rad] -> yaw torque [N.m]."""
    distance: PidGains = PidGains(kp=0.6, ki=0.03, kd=0.3, out_min=-0.35, out_max=0.35,
                                  integral_limit=0.15, direct_acting=True)
    speed: PidGains = PidGains(kp=0.6, ki=0.25, kd=0.0, out_min=-0.2, out_max=0.2,
                               integral_limit=0.15)
    yaw: PidGains = PidGains(kp=0.02, ki=0.002, kd=0.012, out_min=-0.012, out_max=0.012,
                             integral_limit=0.004, direct_acting=True)
    # Forward-force feed-forward from the speed loop (eq 4 inverted; see docs/groundstation.md).
    mass_kg: float = 0.25               # mass plus added mass along body x
    accel_max_m_s2: float = 0.3         # horizontal acceleration at the pitch limit
    drag_n_per_m_s: float = 0.08        # linear drag, feeds the commanded speed forward
    force_x_max_n: float = 0.12
    search_torque_nm: float = 0.006     # yaw torque while SEARCHING (rotates in place)
    search_backoff_n: float = 0.03      # backward force of a search's back-off (no turning)
    # The radio's dead time (delay.py): the loops steer on the track predicted to when their
    # setpoint lands, through this model of the airframe (identified on the simulated one:
    # yaw inertia with added inertia, hull and fin damping; surge mass with added mass, drag)
    latency_compensation: bool = True
    # ... where the link's measured latency reaches this (off again below 0.8 of it): at the
    # recorded campaigns' 10 ms (wifi) and 50 ms (telemetry57600) it left the numbers as they
    # were, within their confidence intervals (docs/groundstation.md "A lossy, slow radio")
    latency_compensation_min_s: float = 0.1
    yaw_inertia_kg_m2: float = 0.0040
    yaw_damping_nm_s: float = 0.0010
    yaw_fin_damping_nm_s2: float = 0.022    # per m/s of forward speed
    yaw_drag_nm_s2: float = 0.0031          # per (rad/s)^2
    surge_mass_kg: float = 0.097
    surge_drag_n_per_m_s: float = 0.010
    surge_drag_n_s2_per_m2: float = 0.0377
    rotor_time_constant_s: float = 0.08     # thrust follows its command with this lag


# The formation shapes (formation.py shape_slots): the paper's law and four slot shapes
SHAPES = ("triangle", "line", "column", "wedge", "paper")
# Who turns the old leader toward the new one while a switch is pending
HANDOVERS = ("auto", "operator")
# Whether the look-round brings the leader back to rest on its starting heading: "auto" where
# the follow tree plans (more followers than the leader takes), "on", "off"
LOOK_ROUND_RETURNS = ("auto", "on", "off")
# [formation] numbers whose range is not simply > 0: (lowest, highest). Signed ones take any
# finite value; a 0 that turns a feature off is allowed.
FORMATION_BOUNDS = {"psi_setpoint_rad": (-math.inf, math.inf),
                    "height_offset_m": (-math.inf, math.inf),
                    "slot_bearing_rad": (-math.inf, math.inf),
                    "handover_brake_per_m_s": (0.0, math.inf), "handover_brake_max": (0.0, 1.0),
                    "thrust_feed_forward": (0.0, 1.0),
                    "look_round_stick": (0.0, 1.0), "regroup_turn_max_rad": (0.0, math.pi),
                    "edge_guard_rad": (0.0, math.pi),
                    "search_directed_gain_per_rad": (0.0, math.inf),
                    "search_directed_torque_nm": (0.0, math.inf),
                    "regroup_pre_turn_rad": (0.0, math.pi / 2.0),
                    "regroup_pre_turn_from_rad": (0.0, math.pi)}
# [gains] numbers that may be 0 (the predictor always on; its damping and drag terms, the
# rotors' lag left out)
GAINS_NON_NEGATIVE = {"latency_compensation_min_s", "yaw_damping_nm_s", "yaw_fin_damping_nm_s2",
                      "yaw_drag_nm_s2", "surge_drag_n_per_m_s", "surge_drag_n_s2_per_m2",
                      "rotor_time_constant_s"}
# [formation] integers: (lowest, highest)
FORMATION_INTEGERS = {"tree_leader_children": (1, 32), "tree_children": (1, 32),
                      "tree_depth_max": (1, 32)}


@dataclass(frozen=True)
class Formation:
    d_setpoint_m: float = 1.5           # paper: d_setpoint = 1.5 m
    psi_setpoint_rad: float = 0.0       # paper: psi_setpoint = 0
    # Beyond the paper: with two or more followers of one leader, each flies a slot of the
    # shape below, within +-slot_bearing_rad in its camera, so that they trail it side by side
    # instead of converging on the same point behind it (and bumping). 0 gives the paper's
    # psi_setpoint for every follower.
    slot_bearing_rad: float = 0.25
    # The formation's shape (formation.py SHAPES): the slots in the leader's frame, each a range
    # and a bearing of the leader as the follower sees it flying the leader's heading.
    # "paper": every follower at d_setpoint and psi_setpoint (the paper's law, no slots).
    shape: str = "triangle"
    rank_spacing_m: float = 0.9         # each rank of a shape this much farther back
    # Slot keeping from the swarm layout (formation.py slot_command): the follower steers
    # toward its slot, this many rad per m of error across its nose, at most slot_turn_max_rad
    # (0.45 and 0.2 with the thrust feed-forward below; before it 0.3 and 0.12: stronger slot
    # keeping alone cost distance error and, with switching, completion)
    slot_gain_rad_per_m: float = 0.45
    slot_turn_max_rad: float = 0.2
    slot_bearing_max_rad: float = 0.30  # never asks for the leader nearer the frame edge
    # Separation (formation.py slot_command): two hulls closer than this (hull to hull) push
    # the follower back by up to separation_range_m and turn its nose away from the other by up
    # to separation_turn_rad, over slot keeping (0.15 toward the other before: a follower still
    # driving on then steered into it; docs/experiment.md "The regroup turned in advance")
    separation_margin_m: float = 0.5
    separation_range_m: float = 0.8
    separation_ahead_max_m: float = 0.4   # one behind it: closer to its target by at most this
    separation_turn_rad: float = 0.3
    # The follow tree (formation.follow_tree): the leader takes at most tree_leader_children
    # followers, every other blimp at most tree_children, no chain deeper than tree_depth_max;
    # the others follow a follower ahead of them that they see. Planned only while more blimps
    # follow than the leader takes: the paper's three blimps all follow the leader; from four
    # on, the triangle's third slot, which sees the leader through the pair's 0.34 m gap, is
    # not used (docs/experiment.md "Four blimps: the leader takes two")
    tree_leader_children: int = 2
    tree_children: int = 2
    tree_depth_max: int = 3
    # The start-up look-round (formation.look_round_step): the leader turns once round in place
    # at this yaw stick, so that its camera sweeps its followers while they watch it (the
    # layout's relative headings, hence the slots); any forward or yaw stick ends it. 0: none
    look_round_stick: float = 0.6
    look_round_timeout_s: float = 20.0
    # ... and brings the leader back to rest on its starting heading (LOOK_ROUND_RETURNS), or
    # lets go at the full circle, where it coasts on (130 deg in 10 s measured). "auto": only
    # where the follow tree plans, which needs who is ahead of whom to hold when the leader
    # sets off; with three blimps the return made every recorded metric worse (the first leg
    # begins 3.5 s earlier, before the followers have formed up: docs/experiment.md)
    look_round_return: str = "auto"
    height_m: float = 1.2               # height target when the leader's height is unknown
    height_offset_m: float = 0.0        # follower height = leader height + offset
    control_rate_hz: float = 20.0       # BLIMP_SETPOINT rate to each blimp
    track_bridge_s: float = 1.0         # a track survives a dropout this long
    # Beyond the paper: no forward drive on a range the camera does not observe (the leader's
    # image cut by the frame border gives a bearing only, and the filter's distance drifts):
    # above this distance sigma the follower only turns toward the bearing
    range_sigma_max_m: float = 0.15
    search_timeout_s: float = 20.0      # a search this long raises the lost-leader alert
    # Beyond the paper: a search that has turned this long without finding its target backs
    # away for search_backoff_s, then turns again (and again every search_backoff_after_s): a
    # target closer than the camera can see whole (under ~0.5 m) is never found by turning.
    # As long as search_timeout_s: only a search the operator has been alerted to (12 s cut
    # short designed searches that would have ended by turning)
    search_backoff_after_s: float = 20.0
    search_backoff_s: float = 3.0
    assistant_turn_rate_rad_s: float = 0.35  # switch assistant: commanded turn "sharp"
    assistant_hold_s: float = 1.0
    # The handover (docs/groundstation.md "The handover"). "auto": while a switch is pending,
    # the ground station turns the old leader, the short way, to where the swarm layout places
    # the new leader (yaw stick gain and rate damping below), unless the operator's stick
    # moves; "operator": the paper's, the operator yaws it by hand (the Fig. 4 error says so)
    handover: str = "auto"
    handover_gain_per_rad: float = 2.5
    # the handover's yaw torque at full stick [N.m]: the airframe's whole differential thrust,
    # 2 x 0.06 N x 0.15 m (the operator's stick, StickScale, has 0.012: the pivot took 3.45 s
    # median with it, 2.65 s with this; docs/experiment.md "The regroup turned in advance")
    handover_torque_nm: float = 0.018
    handover_damping_s: float = 0.8
    # ... and may brake it: a reverse forward stick of handover_brake_per_m_s per m/s of the
    # speed along its nose that the layout estimates (within handover_brake_max of full stick),
    # so that it pivots in place instead of coasting on through its turn. 0 (the default) turns
    # it off: it cuts the switch to 2.6 s but brings contacts on LR and the zigzag
    # (docs/experiment.md "Braking the old leader")
    handover_brake_per_m_s: float = 0.0
    handover_brake_max: float = 0.45
    # A follower's forward force adds this fraction of the forward force whom it follows was
    # sent (its setpoint), along the follower's nose (the layout's relative heading): the
    # same airframe at the same force flies the same speed, so the follower's speed loop
    # only corrects what differs; 0 turns it off
    thrust_feed_forward: float = 1.0
    # a pending switch without mutual visibility is given up after this long [s]
    switch_timeout_s: float = 10.0
    # at a switch, a blimp that holds a valid track of whom it follows keeps following it (the
    # old leader's followers follow the old leader, which follows the new one) until it holds
    # a valid track of the new leader, instead of searching for it
    handover_keep_tracks: bool = True
    # ... and turns to the leader as soon as the swarm layout places it no nearer than the
    # join range, no farther than regroup_range_max_m and within regroup_turn_max_rad of its
    # camera's axis (a directed search of a short turn); 0 turns this off (it waits until the
    # leader comes into its camera by itself)
    regroup_turn_max_rad: float = 1.6
    regroup_range_max_m: float = 2.6
    # ... and, while it keeps following it and the layout places the leader beyond
    # regroup_pre_turn_from_rad of its camera's axis, holds whom it follows regroup_pre_turn_rad
    # to the far side of its frame: it is turned that much toward the leader when it regroups,
    # so its blind turn is shorter (docs/experiment.md "The regroup turned in advance"); 0: off
    regroup_pre_turn_rad: float = 0.3
    regroup_pre_turn_from_rad: float = 0.5
    # a searching blimp the layout places within search_close_m straight ahead of its camera
    # (|bearing| < search_close_bearing_rad) backs away instead of turning: too near to be seen
    search_close_m: float = 1.0
    search_close_bearing_rad: float = 0.5
    # ... for the first search_directed_s of a search, unless the target was in view less than
    # search_recent_s before at a bearing beyond search_edge_rad (then toward where it was last
    # seen: it left the frame on that side)
    search_directed_s: float = 5.0
    search_recent_s: float = 3.0
    search_edge_rad: float = 0.3
    # a follower whose leader is seen beyond this bearing turns toward it at the yaw loop's
    # whole torque (control.follower_step), before the leader leaves the frame; 0: off
    edge_guard_rad: float = 0.45
    # the directed search's turn: yaw torque (of the yaw loop's limit) per rad of the placed
    # bearing, less search_directed_damping_s per rad/s of the gyro rate; 0: the scan's torque
    search_directed_gain_per_rad: float = 2.5
    search_directed_damping_s: float = 0.8
    # ... at this yaw torque at full turn [N.m]: the airframe's whole differential thrust (0:
    # the yaw loop's limit, [gains] yaw.out_max, 0.012 N.m, as before)
    search_directed_torque_nm: float = 0.018


@dataclass(frozen=True)
class Identity:
    """How a blimp looks to the others: colour band hue range (OpenCV HSV, hue 0..179, wraps
    when lo > hi) and/or an ArUco id (DICT_4X4_50) of side `aruco_size_m`. `tinted`: the whole
    envelope is in the identity colour (visible from any side; the band alone hides behind the
    envelope's end caps when seen near the nose or tail axis)."""
    hue_range: tuple[int, int] | None = None
    aruco_id: int | None = None
    aruco_size_m: float = 0.1
    sat_min: int = 110
    val_min: int = 60
    tinted: bool = False  # the whole envelope wears the colour (not only the band)


@dataclass(frozen=True)
class Calibration:
    """A camera as a pinhole: focal length and principal point in pixels. From a swarm file
    either directly or from (d0, l0_f) by eq (1): f = d0 * l0_f / L0."""
    focal_px: float
    principal_point_px: tuple[float, float]
    image_size_px: tuple[int, int] = DEFAULT_IMAGE_SIZE_PX
    # lens distortion, OpenCV's (k1, k2, p1, p2[, k3]) from `blimp-gs calibrate --chessboard`;
    # () for a pinhole. Detections are undistorted (groundstation/lens.py) before eqs 1-3
    distortion: tuple[float, ...] = ()

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan(self.image_size_px[0] / 2.0 / self.focal_px)

    @property
    def distorted(self) -> bool:
        return any(c != 0.0 for c in self.distortion)


def focal_from_fov(image_width_px: int, hfov_rad: float) -> float:
    return image_width_px / 2.0 / math.tan(hfov_rad / 2.0)


def default_calibration() -> Calibration:
    w, h = DEFAULT_IMAGE_SIZE_PX
    return Calibration(focal_from_fov(w, DEFAULT_HFOV_RAD), (w / 2.0, h / 2.0), (w, h))


@dataclass(frozen=True)
class BlimpConfig:
    sysid: int
    mavlink_url: str
    camera: str                          # device index ("0"), URL, or file
    identity: Identity
    calibration: Calibration
    l0_m: float = DEFAULT_L0_M           # L0 of eqs (1)-(3) as seen by the others
    envelope_length_m: float = DEFAULT_ENVELOPE_LENGTH_M


@dataclass(frozen=True)
class SwarmConfig:
    blimps: tuple[BlimpConfig, ...]
    formation: Formation = field(default_factory=Formation)
    gains: Gains = field(default_factory=Gains)
    leader_sysid: int = 0                # 0: the first blimp
    signing_key: bytes | None = None     # 32 bytes; sign every message when set
    gcs_sysid: int = 255
    source: str = "<built-in>"

    @property
    def order(self) -> tuple[int, ...]:
        """The swarm order of the turn rule (blimp i+1 / i+2)."""
        return tuple(b.sysid for b in self.blimps)

    def blimp(self, sysid: int) -> BlimpConfig:
        for b in self.blimps:
            if b.sysid == sysid:
                return b
        raise KeyError(sysid)

    @property
    def initial_leader(self) -> int:
        return self.leader_sysid or self.blimps[0].sysid


# ---------------------------------------------------------------------------------------------
# Line lookup: tomllib keeps no positions, so find them in the text.

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEYLINE = re.compile(r"^\s*([A-Za-z0-9_\-\"'.\s]+?)\s*=")


def _split_key(text: str) -> list[str]:
    return [part.strip().strip("\"'") for part in text.split(".")]


def key_lines(text: str) -> dict[tuple, int]:
    """Map every table and key path (array-of-table entries indexed) to its 1-based line."""
    lines: dict[tuple, int] = {}
    counts: dict[tuple, int] = {}
    table: tuple = ()
    depth = 0
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0] if '"' not in raw and "'" not in raw else raw
        if depth > 0:  # inside a multi-line array
            depth += line.count("[") - line.count("]")
            continue
        header = _HEADER.match(line)
        if header and "=" not in line:
            path = tuple(_split_key(header.group(2)))
            if header.group(1) == "[[":
                base: tuple = ()
                for part in path[:-1]:
                    base = base + (part,)
                    if base in counts:
                        base = base + (counts[base] - 1,)
                key = base + (path[-1],)
                counts[key] = counts.get(key, 0) + 1
                table = key + (counts[key] - 1,)
            else:
                resolved: tuple = ()
                for part in path:
                    resolved = resolved + (part,)
                    if resolved in counts:
                        resolved = resolved + (counts[resolved] - 1,)
                table = resolved
            lines.setdefault(table, number)
            continue
        match = _KEYLINE.match(line)
        if match:
            path = table + tuple(_split_key(match.group(1)))
            lines.setdefault(path, number)
            value = line[match.end():]
            depth = value.count("[") - value.count("]")
            depth = max(depth, 0)
    return lines


class _Reader:
    """Validates one parsed TOML document, raising ConfigError with file, line and key."""

    def __init__(self, file: str, text: str):
        self.file = file
        self.lines = key_lines(text)

    def line_of(self, path: tuple) -> int | None:
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return None

    def fail(self, path: tuple, message: str) -> ConfigError:
        key = ".".join(f"[{p}]" if isinstance(p, int) else p for p in path).replace(".[", "[")
        return ConfigError(self.file, self.line_of(path), key or "<top>", message)

    def table(self, data: Any, path: tuple, allowed: set[str]) -> dict:
        if not isinstance(data, dict):
            raise self.fail(path, f"expected a table, got {type(data).__name__}")
        for key in data:
            if key not in allowed:
                raise self.fail(path + (key,),
                                f"unknown key (expected one of: {', '.join(sorted(allowed))})")
        return data

    def number(self, data: dict, path: tuple, key: str, default: float | None = None,
               lo: float = -math.inf, hi: float = math.inf, positive: bool = False) -> float:
        if key not in data:
            if default is None:
                raise self.fail(path + (key,), "missing (required)")
            return default
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path + (key,), f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):   # no setting of a flying swarm may be NaN or infinite
            raise self.fail(path + (key,), f"must be finite, got {value}")
        if positive and value <= 0.0:
            raise self.fail(path + (key,), f"must be > 0, got {value}")
        if not lo <= value <= hi:
            raise self.fail(path + (key,), f"must be within [{lo}, {hi}], got {value}")
        return value

    def integer(self, data: dict, path: tuple, key: str, default: int | None = None,
                lo: int = -(2**31), hi: int = 2**31) -> int:
        if key not in data:
            if default is None:
                raise self.fail(path + (key,), "missing (required)")
            return default
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path + (key,), f"expected an integer, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(path + (key,), f"must be within [{lo}, {hi}], got {value}")
        return value

    def boolean(self, data: dict, path: tuple, key: str, default: bool | None = None) -> bool:
        if key not in data:
            if default is None:
                raise self.fail(path + (key,), "missing (required)")
            return default
        value = data[key]
        if not isinstance(value, bool):
            raise self.fail(path + (key,), f"expected true or false, got {value!r}")
        return value

    def string(self, data: dict, path: tuple, key: str, default: str | None = None,
               allow_int: bool = False) -> str:
        if key not in data:
            if default is None:
                raise self.fail(path + (key,), "missing (required)")
            return default
        value = data[key]
        if allow_int and isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            return str(value)  # a camera device index
        if not isinstance(value, str) or not value.strip():
            raise self.fail(path + (key,), f"expected a non-empty string, got {value!r}")
        return value

    def pair(self, data: dict, path: tuple, key: str, integer: bool = False) -> tuple:
        value = data[key]
        ok = isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        if ok and integer:
            ok = all(isinstance(v, int) for v in value)
        if not ok:
            kind = "integers" if integer else "numbers"
            raise self.fail(path + (key,), f"expected a pair of {kind}, got {value!r}")
        return tuple(int(v) for v in value) if integer else tuple(float(v) for v in value)

    # -- sections --------------------------------------------------------------------------

    def pid(self, data: Any, path: tuple, base: PidGains) -> PidGains:
        names = {f.name for f in fields(PidGains)}
        data = self.table(data, path, names)
        values: dict[str, Any] = {}
        for f in fields(PidGains):
            if f.name == "direct_acting":
                continue  # a property of the loop, not a tuning choice
            if f.name in data:
                values[f.name] = self.number(data, path, f.name)
        gains = PidGains(**{**base.__dict__, **values})
        if gains.out_min >= gains.out_max:
            raise self.fail(path + ("out_max",), "must be greater than out_min")
        if gains.kp < 0 or gains.ki < 0 or gains.kd < 0:
            raise self.fail(path, "gains kp, ki, kd must be >= 0 (signs are fixed by the loop)")
        return gains

    def gains(self, data: Any, path: tuple) -> Gains:
        base = Gains()
        data = self.table(data, path, {f.name for f in fields(Gains)})
        values: dict[str, Any] = {}
        for name in ("distance", "speed", "yaw"):
            if name in data:
                values[name] = self.pid(data[name], path + (name,), getattr(base, name))
        if "latency_compensation" in data:
            values["latency_compensation"] = self.boolean(data, path, "latency_compensation")
        for f in fields(Gains):
            if f.name in data and f.name not in values:
                if f.name in GAINS_NON_NEGATIVE:     # a 0 that leaves a term out
                    values[f.name] = self.number(data, path, f.name, lo=0.0)
                else:
                    values[f.name] = self.number(data, path, f.name, positive=True)
        return Gains(**{**base.__dict__, **values})

    def formation(self, data: Any, path: tuple) -> Formation:
        base = Formation()
        data = self.table(data, path, {f.name for f in fields(Formation)})
        values = {}
        if "shape" in data:
            values["shape"] = self.string(data, path, "shape")
            if values["shape"] not in SHAPES:
                raise self.fail(path + ("shape",), f"unknown shape {values['shape']!r} "
                                f"(one of: {', '.join(SHAPES)})")
        if "handover" in data:
            values["handover"] = self.string(data, path, "handover")
            if values["handover"] not in HANDOVERS:
                raise self.fail(path + ("handover",), f"unknown handover "
                                f"{values['handover']!r} (one of: {', '.join(HANDOVERS)})")
        if "look_round_return" in data:
            values["look_round_return"] = self.string(data, path, "look_round_return")
            if values["look_round_return"] not in LOOK_ROUND_RETURNS:
                raise self.fail(path + ("look_round_return",), f"unknown look_round_return "
                                f"{values['look_round_return']!r} (one of: "
                                f"{', '.join(LOOK_ROUND_RETURNS)})")
        if "handover_keep_tracks" in data:
            values["handover_keep_tracks"] = self.boolean(data, path, "handover_keep_tracks")
        for f in fields(Formation):
            if f.name in data and f.name not in ("shape", "handover", "handover_keep_tracks",
                                                 "look_round_return"):
                if f.name in FORMATION_INTEGERS:
                    lo, hi = FORMATION_INTEGERS[f.name]
                    values[f.name] = self.integer(data, path, f.name, lo=lo, hi=hi)
                elif f.name in FORMATION_BOUNDS:
                    lo, hi = FORMATION_BOUNDS[f.name]
                    values[f.name] = self.number(data, path, f.name, lo=lo, hi=hi)
                else:
                    values[f.name] = self.number(data, path, f.name, positive=True)
        return Formation(**{**base.__dict__, **values})

    def identity(self, data: Any, path: tuple) -> Identity:
        data = self.table(data, path, {"hue_range", "aruco_id", "aruco_size_m", "sat_min",
                                       "val_min", "tinted"})
        tinted = self.boolean(data, path, "tinted", False)
        hue = None
        if "hue_range" in data:
            hue = self.pair(data, path, "hue_range", integer=True)
            if not all(0 <= h < 180 for h in hue):
                raise self.fail(path + ("hue_range",), f"hues must be in [0, 180), got {hue}")
        aruco = None
        if "aruco_id" in data:
            aruco = self.integer(data, path, "aruco_id", lo=0, hi=49)
        if hue is None and aruco is None:
            raise self.fail(path, "needs hue_range and/or aruco_id")
        return Identity(hue, aruco, self.number(data, path, "aruco_size_m", 0.1, positive=True),
                        self.integer(data, path, "sat_min", 110, 0, 255),
                        self.integer(data, path, "val_min", 60, 0, 255), tinted)

    def calibration(self, data: Any, path: tuple, l0_m: float) -> Calibration:
        data = self.table(data, path, {"d0_m", "l0_f_px", "focal_px", "principal_point_px",
                                       "image_size_px", "distortion"})
        distortion = self.distortion(data, path)
        size = DEFAULT_IMAGE_SIZE_PX
        if "image_size_px" in data:
            size = self.pair(data, path, "image_size_px", integer=True)
            if min(size) <= 0:
                raise self.fail(path + ("image_size_px",), "must be positive")
        if "principal_point_px" in data:
            centre = self.pair(data, path, "principal_point_px")
        else:
            centre = (size[0] / 2.0, size[1] / 2.0)
        has_focal = "focal_px" in data
        has_d0 = "d0_m" in data or "l0_f_px" in data
        if has_focal and has_d0:
            raise self.fail(path + ("focal_px",), "give either focal_px or (d0_m, l0_f_px)")
        if has_focal:
            focal = self.number(data, path, "focal_px", positive=True)
        elif has_d0:
            d0 = self.number(data, path, "d0_m", positive=True)
            l0f = self.number(data, path, "l0_f_px", positive=True)
            focal = d0 * l0f / l0_m  # eq (1)
        else:
            focal = focal_from_fov(size[0], DEFAULT_HFOV_RAD)
        return Calibration(focal, centre, size, distortion)

    def distortion(self, data: dict, path: tuple) -> tuple[float, ...]:
        """`distortion = [k1, k2, p1, p2]` or `[k1, k2, p1, p2, k3]`: finite, |c| <= 10."""
        if "distortion" not in data:
            return ()
        value = data["distortion"]
        where = path + ("distortion",)
        if (not isinstance(value, list) or len(value) not in (4, 5)
                or not all(isinstance(c, int | float) and not isinstance(c, bool)
                           for c in value)):
            raise self.fail(where, "must be 4 or 5 numbers: [k1, k2, p1, p2] or "
                                   "[k1, k2, p1, p2, k3] (blimp-gs calibrate --chessboard)")
        out = tuple(float(c) for c in value)
        if not all(math.isfinite(c) and abs(c) <= 10.0 for c in out):
            raise self.fail(where, f"must be finite and within +-10, got {list(out)}")
        return out

    def blimp(self, data: Any, path: tuple) -> BlimpConfig:
        data = self.table(data, path, {"sysid", "mavlink", "camera", "identity", "l0_m",
                                       "envelope_length_m", "calibration"})
        sysid = self.integer(data, path, "sysid", lo=1, hi=254)
        l0 = self.number(data, path, "l0_m", DEFAULT_L0_M, positive=True)
        if "identity" not in data:
            raise self.fail(path + ("identity",), "missing (required)")
        return BlimpConfig(
            sysid=sysid,
            mavlink_url=self.string(data, path, "mavlink"),
            camera=self.string(data, path, "camera", allow_int=True),
            identity=self.identity(data["identity"], path + ("identity",)),
            calibration=self.calibration(data.get("calibration", {}), path + ("calibration",),
                                         l0),
            l0_m=l0,
            envelope_length_m=self.number(data, path, "envelope_length_m",
                                          DEFAULT_ENVELOPE_LENGTH_M, positive=True))

    def swarm(self, data: dict) -> SwarmConfig:
        data = self.table(data, (), {"blimp", "formation", "gains", "swarm"})
        swarm = self.table(data.get("swarm", {}), ("swarm",),
                           {"leader", "signing_key_hex", "gcs_sysid"})
        raw = data.get("blimp")
        if not isinstance(raw, list) or not raw:
            raise self.fail(("blimp",), "needs at least one [[blimp]] table")
        blimps = [self.blimp(b, ("blimp", k)) for k, b in enumerate(raw)]
        seen: dict[int, int] = {}
        for k, b in enumerate(blimps):
            if b.sysid in seen:
                raise self.fail(("blimp", k, "sysid"),
                                f"sysid {b.sysid} already used by blimp[{seen[b.sysid]}]")
            seen[b.sysid] = k
        key = None
        if "signing_key_hex" in swarm:
            text = self.string(swarm, ("swarm",), "signing_key_hex")
            try:
                key = bytes.fromhex(text)
            except ValueError:
                key = b""
            if len(key) != 32:
                raise self.fail(("swarm", "signing_key_hex"), "expected 64 hex digits (32 bytes)")
        leader = self.integer(swarm, ("swarm",), "leader", 0, 0, 254)
        if leader and leader not in seen:
            raise self.fail(("swarm", "leader"), f"no blimp has sysid {leader}")
        return SwarmConfig(
            blimps=tuple(blimps),
            formation=self.formation(data.get("formation", {}), ("formation",)),
            gains=self.gains(data.get("gains", {}), ("gains",)),
            leader_sysid=leader, signing_key=key,
            gcs_sysid=self.integer(swarm, ("swarm",), "gcs_sysid", 255, 1, 255),
            source=self.file)


def parse_swarm(text: str, file: str = "<string>") -> SwarmConfig:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        found = re.search(r"line (\d+)", str(exc))
        raise ConfigError(file, int(found.group(1)) if found else None, "<syntax>",
                          str(exc)) from None
    return _Reader(file, text).swarm(data)


def load_swarm(path: str | Path) -> SwarmConfig:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), None, "<file>", exc.strerror or str(exc)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), None, "<file>",
                          f"not UTF-8 text (byte {exc.start}): a swarm file is TOML") from None
    return parse_swarm(text, str(path))


def load_calibration(path: str | Path) -> Calibration:
    """A camera calibration file: the `[calibration]` table that `blimp-gs calibrate --out`
    writes (the keys of a swarm file's [blimp.calibration]), for `blimp-gs fly --sitl N
    --calibration FILE`. Errors name the file, line and key, as the swarm file's do."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except OSError as exc:
        raise ConfigError(str(path), None, "<file>", exc.strerror or str(exc)) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(str(path), None, "<syntax>", str(exc)) from None
    reader = _Reader(str(path), text)
    data = reader.table(data, (), {"calibration"})
    if "calibration" not in data:
        raise reader.fail(("calibration",), "missing: the file holds a [calibration] table "
                                            "(blimp-gs calibrate --out FILE writes one)")
    return reader.calibration(data["calibration"], ("calibration",), DEFAULT_L0_M)


def with_calibration(cfg: SwarmConfig, path: str | Path) -> SwarmConfig:
    """cfg with every blimp's camera calibrated as the file at `path` says (load_calibration):
    the simulated swarm of `blimp-gs fly --sitl N --calibration FILE`, and its replay."""
    cal = load_calibration(path)
    return replace(cfg, blimps=tuple(replace(b, calibration=cal) for b in cfg.blimps))


# ---------------------------------------------------------------------------------------------

def sitl_identity(sysid: int, tinted: bool = False, aruco: bool = False) -> Identity:
    """The simulator's identity for `sysid`, from the contract table both sides import
    (blimpspec/identity.py); `aruco`: the simulator draws markers (id = sysid) on the bands. A
    system id beyond the table has no colour the simulator paints: a ValueError says so."""
    marker = sysid if aruco and sysid < 50 else None
    if sysid not in identity_table.IDENTITIES:
        if marker is not None:
            return Identity(None, marker, identity_table.ARUCO_SIZE_M, tinted=tinted)
        raise ValueError(f"blimp {sysid} has no identity colour: blimpspec/identity.py defines "
                         f"{len(identity_table.IDENTITIES)} (system ids 1.."
                         f"{max(identity_table.IDENTITIES)})")
    lo, hi = identity_table.hue_range(sysid)
    return Identity((int(lo), int(hi)), marker, identity_table.ARUCO_SIZE_M,
                    identity_table.SAT_MIN, identity_table.VAL_MIN, tinted)


def sitl_config(n: int, host: str = "127.0.0.1", formation: Formation | None = None,
                gains: Gains | None = None, signing_key: bytes | None = None,
                tinted: bool = False, aruco: bool = False, mavlink_port_base: int = 14560,
                video_port_base: int = 8600) -> SwarmConfig:
    """`blimp-gs fly --sitl N`: blimp k (1..N) at udpout:host:14560+k, camera at
    http://host:8600+k/stream.mjpg, the simulator's identities and the contract camera."""
    if not 1 <= n <= 16:
        raise ValueError(f"--sitl takes 1..16 blimps, got {n}")
    blimps = tuple(
        BlimpConfig(sysid=k, mavlink_url=f"udpout:{host}:{mavlink_port_base + k}",
                    camera=f"http://{host}:{video_port_base + k}/stream.mjpg",
                    identity=sitl_identity(k, tinted, aruco),
                    calibration=default_calibration())
        for k in range(1, n + 1))
    return SwarmConfig(blimps=blimps, formation=formation or Formation(),
                       gains=gains or Gains(), signing_key=signing_key, source=f"--sitl {n}")
