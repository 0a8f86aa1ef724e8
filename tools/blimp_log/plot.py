"""`blimp-log plot` (issue 9): PNG figures (matplotlib, Agg) of height, attitude, setpoint vs
response, rotor commands, follower estimates (distance d and bearing psi, paper eqs 1-3, logged as
NAMED_VALUE_FLOAT "d_<obs>_<tgt>" [m] / "psi_<obs>_<tgt>" [rad]), formation area (the
experiment's definition, sitl/metrics.py formation_area) and top-view trajectories from simulator
ground truth (blimp-sitl's truth CSV, sitl/log.py). A figure whose data is absent says so. Series
are decimated past MAX_POINTS, so memory stays bounded on any log.
"""

from __future__ import annotations

import re
from array import array
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blimpspec.truth import parse_pose
from tools.blimp_log.reader import TlogReader

MAX_POINTS = 200_000
ROTORS = ("left", "right", "front vertical", "rear vertical")
_ESTIMATE = re.compile(r"^(d|psi)_(\d+)_(\d+)$")


class Series:
    """(t, v) samples; when full, every other sample is dropped and the stride doubles."""

    def __init__(self) -> None:
        self.t = array("d")
        self.v = array("d")
        self._stride = 1
        self._seen = 0

    def add(self, t: float, v: float) -> None:
        self._seen += 1
        if (self._seen - 1) % self._stride:
            return
        self.t.append(t)
        self.v.append(v)
        if len(self.t) >= MAX_POINTS:
            self.t, self.v = self.t[::2], self.v[::2]
            self._stride *= 2

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Collected:
    """Series keyed by (sysid, name); truth keyed by sysid -> (t, x, y) from the truth CSV."""
    series: dict[tuple[int, str], Series] = field(default_factory=lambda: defaultdict(Series))
    truth: dict[int, tuple[array, array, array]] = field(default_factory=dict)
    truth_note: str = ""

    def get(self, sysid: int, name: str) -> Series | None:
        s = self.series.get((sysid, name))
        return s if s is not None and len(s) else None

    def sysids(self, name: str) -> list[int]:
        return sorted({k[0] for k, s in self.series.items() if k[1] == name and len(s)})


def _state(c: Collected, t: float, sysid: int, msg: Any) -> None:
    for name in ("height_m", "climb_rate_m_s", "roll_rad", "pitch_rad", "yaw_rad",
                 "yaw_rate_rad_s"):
        c.series[(sysid, name)].add(t, getattr(msg, name))
    for k, v in enumerate(msg.rotor):
        c.series[(sysid, f"rotor{k}")].add(t, v)


def _attitude(c: Collected, t: float, sysid: int, msg: Any) -> None:
    for name in ("roll", "pitch", "yaw"):
        c.series[(sysid, f"att_{name}")].add(t, getattr(msg, name))


def _distance(c: Collected, t: float, sysid: int, msg: Any) -> None:
    c.series[(sysid, "range_m")].add(t, msg.current_distance / 100.0)


def _setpoint(c: Collected, t: float, sysid: int, msg: Any) -> None:
    target = msg.target_system
    c.series[(target, "sp_force_z_n")].add(t, msg.force_z_n)
    c.series[(target, "sp_torque_z_nm")].add(t, msg.torque_z_nm)
    if msg.mode == 2:                      # BLIMP_SETPOINT_MODE_FOLLOWER: targets in use
        c.series[(target, "sp_height_m")].add(t, msg.height_m)
        c.series[(target, "sp_pitch_rad")].add(t, msg.pitch_rad)


def _named(c: Collected, t: float, sysid: int, msg: Any) -> None:
    m = _ESTIMATE.match(msg.name)
    if m:
        c.series[(int(m.group(2)), f"est_{m.group(1)}_{m.group(3)}")].add(t, msg.value)


HANDLERS = {"BLIMP_STATE": _state, "ATTITUDE": _attitude, "DISTANCE_SENSOR": _distance,
            "BLIMP_SETPOINT": _setpoint, "NAMED_VALUE_FLOAT": _named}


def read_truth(path: Path, c: Collected) -> None:
    """`pose` rows of blimp-sitl's truth CSV (blimpspec/truth.py); others are skipped."""
    rows: dict[int, tuple[array, array, array]] = {}
    with open(path, encoding="ascii", errors="replace") as f:
        for line in f:
            pose = parse_pose(line)
            if pose is None:
                continue
            tr = rows.setdefault(pose.sysid, (array("d"), array("d"), array("d")))
            if len(tr[0]) < MAX_POINTS:
                tr[0].append(pose.time_us / 1e6), tr[1].append(pose.north_m)
                tr[2].append(pose.east_m)
    c.truth = rows
    c.truth_note = f"ground truth from {path.name}" if rows else f"{path.name} holds no poses"


def default_truth(log: Path) -> Path:
    """The ground truth beside a log: <name>.truth.csv (a recorded experiment trial) when it
    exists, else truth.csv (`blimp-sitl run --log truth.csv`)."""
    own = log.with_name(log.stem + ".truth.csv")
    return own if own.exists() else log.with_name("truth.csv")


def collect(reader: TlogReader, truth: str | None = None) -> Collected:
    c = Collected()
    t0 = None
    for rec in reader:
        t0 = rec.t_us if t0 is None else t0
        handler = HANDLERS.get(rec.msg.get_type())
        if handler is not None:
            handler(c, (rec.t_us - t0) / 1e6, rec.msg.get_srcSystem(), rec.msg)
    path = Path(truth) if truth else default_truth(reader.path)
    if path.exists():
        read_truth(path, c)
    else:
        c.truth_note = (f"no simulator ground truth ({path} not found)" if truth
                        else "no simulator ground truth in or beside this log")
    return c


def formation_area(c: Collected) -> tuple[list[float], list[float]]:
    """The experiment's formation area (sitl/metrics.py formation_area: the triangle of three
    blimps, the mean of the triangles of consecutive blimps (k, k+1, k+2) for more) of the
    blimps in sysid order (the swarm order of the simulator's configuration) at each truth time
    that has every blimp."""
    import numpy as np

    from sitl.metrics import formation_area as area_of

    ids = sorted(c.truth)
    if len(ids) < 3:
        return [], []
    index = [{t: k for k, t in enumerate(c.truth[i][0])} for i in ids]
    times = [t for t in c.truth[ids[0]][0] if all(t in ix for ix in index[1:])]
    if not times:
        return [], []
    pos = np.array([[(c.truth[i][1][ix[t]], c.truth[i][2][ix[t]])
                     for i, ix in zip(ids, index, strict=True)] for t in times])
    return times, [float(a) for a in area_of(pos)]


def _figure(rows: int = 1, size: tuple[float, float] | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=size or (10, 2.6 * rows + 0.8), sharex=True,
                             squeeze=False)
    return plt, fig, [a[0] for a in axes]


def _empty(path: Path, title: str, note: str) -> tuple[Path, str]:
    plt, fig, (ax,) = _figure()
    ax.set_title(title)
    ax.text(0.5, 0.5, note, ha="center", va="center", transform=ax.transAxes)
    ax.set_axis_off()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path, note


def _save(plt, fig, axes, path: Path, xlabel: str = "time since log start [s]") -> None:
    axes[-1].set_xlabel(xlabel)
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_height(c: Collected, path: Path) -> tuple[Path, str]:
    ids = sorted(set(c.sysids("height_m")) | set(c.sysids("range_m")))
    if not ids:
        return _empty(path, "height", "no BLIMP_STATE or DISTANCE_SENSOR in this log")
    plt, fig, (ax,) = _figure()
    for i in ids:
        for name, label, style in (("height_m", "height estimate", "-"),
                                   ("range_m", "laser range", ":"),
                                   ("sp_height_m", "height target", "--")):
            s = c.get(i, name)
            if s is not None:
                ax.plot(s.t, s.v, style, label=f"sysid {i} {label}")
    ax.set_title("height")
    ax.set_ylabel("[m]")
    _save(plt, fig, [ax], path)
    return path, ""


def plot_attitude(c: Collected, path: Path) -> tuple[Path, str]:
    src = "BLIMP_STATE" if c.sysids("roll_rad") else "ATTITUDE"
    keys = ("roll_rad", "pitch_rad", "yaw_rad") if src == "BLIMP_STATE" else (
        "att_roll", "att_pitch", "att_yaw")
    ids = c.sysids(keys[0])
    if not ids:
        return _empty(path, "attitude", "no BLIMP_STATE or ATTITUDE in this log")
    plt, fig, axes = _figure(3)
    for ax, key, title in zip(axes, keys, ("roll", "pitch", "yaw"), strict=True):
        for i in ids:
            s = c.get(i, key)
            if s is not None:
                ax.plot(s.t, s.v, label=f"sysid {i}")
        ax.set_ylabel(f"{title} [rad]")
    axes[0].set_title(f"attitude ({src})")
    _save(plt, fig, axes, path)
    return path, ""


SETPOINT_PAIRS = [
    # (target series, response series, label, unit)
    ("sp_height_m", "height_m", "height", "m"),
    ("sp_pitch_rad", "pitch_rad", "pitch", "rad"),
    ("sp_force_z_n", "climb_rate_m_s", "vertical force (N, down) / climb rate (m/s, up)", ""),
    ("sp_torque_z_nm", "yaw_rate_rad_s", "yaw torque (N.m) / yaw rate (rad/s)", ""),
]


def plot_setpoint(c: Collected, path: Path) -> tuple[Path, str]:
    ids = sorted({i for sp, _, _, _ in SETPOINT_PAIRS for i in c.sysids(sp)})
    if not ids:
        return _empty(path, "setpoint vs response", "no BLIMP_SETPOINT in this log")
    plt, fig, axes = _figure(len(SETPOINT_PAIRS))
    for ax, (sp, resp, label, unit) in zip(axes, SETPOINT_PAIRS, strict=True):
        for i in ids:
            s, r = c.get(i, sp), c.get(i, resp)
            if s is not None:
                ax.step(s.t, s.v, where="post", label=f"sysid {i} setpoint")
            if r is not None:
                ax.plot(r.t, r.v, label=f"sysid {i} response")
        ax.set_ylabel(f"{label} [{unit}]" if unit else label, fontsize="small")
    axes[0].set_title("setpoint vs response")
    _save(plt, fig, axes, path)
    return path, ""


def plot_rotors(c: Collected, path: Path) -> tuple[Path, str]:
    ids = c.sysids("rotor0")
    if not ids:
        return _empty(path, "rotor commands", "no BLIMP_STATE in this log")
    plt, fig, axes = _figure(len(ids))
    for ax, i in zip(axes, ids, strict=True):
        for k, name in enumerate(ROTORS):
            s = c.get(i, f"rotor{k}")
            ax.plot(s.t, s.v, label=name)
        ax.set_ylabel(f"sysid {i} [-1, 1]")
        ax.set_ylim(-1.05, 1.05)
    axes[0].set_title("rotor commands after the mixer")
    _save(plt, fig, axes, path)
    return path, ""


def plot_follower(c: Collected, path: Path) -> tuple[Path, str]:
    keys = sorted(k for k, s in c.series.items() if k[1].startswith("est_") and len(s))
    if not keys:
        return _empty(path, "follower estimates", "no follower estimates in this log "
                      "(NAMED_VALUE_FLOAT d_<obs>_<tgt> / psi_<obs>_<tgt>)")
    plt, fig, axes = _figure(2)
    for obs, name in keys:
        kind, tgt = name[4:].split("_")
        ax = axes[0] if kind == "d" else axes[1]
        s = c.series[(obs, name)]
        ax.plot(s.t, s.v, label=f"{obs} sees {tgt}")
    axes[0].set_ylabel("distance d [m]")
    axes[1].set_ylabel("bearing psi [rad]")
    axes[0].set_title("estimated follower distance and bearing (paper eqs 1-3)")
    _save(plt, fig, axes, path)
    return path, ""


def plot_area(c: Collected, path: Path) -> tuple[Path, str]:
    times, areas = formation_area(c)
    if not times:
        note = c.truth_note if not c.truth else "ground truth holds fewer than 3 blimps"
        return _empty(path, "formation area", note)
    plt, fig, (ax,) = _figure()
    ax.plot(times, areas)
    ax.set_ylabel("area [m^2]")
    ids = sorted(c.truth)
    what = ("triangle of blimps" if len(ids) == 3
            else "mean of the triangles of consecutive blimps (k, k+1, k+2) of")
    ax.set_title(f"formation area (the experiment's): {what} {ids}")
    _save(plt, fig, [ax], path, xlabel="simulated time [s]")
    return path, c.truth_note


def plot_trajectories(c: Collected, path: Path) -> tuple[Path, str]:
    if not c.truth:
        return _empty(path, "top-view trajectories", c.truth_note)
    plt, fig, (ax,) = _figure(size=(8, 7))
    for i, (_, x, y) in sorted(c.truth.items()):
        ax.plot(y, x, label=f"sysid {i}")          # east to the right, north up
        ax.plot(y[0], x[0], "o", color=ax.lines[-1].get_color())
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_ylabel("north x [m]")
    ax.set_title("top view (o: start)")
    _save(plt, fig, [ax], path, xlabel="east y [m]")
    return path, c.truth_note


FIGURES = [("height", plot_height), ("attitude", plot_attitude), ("setpoint", plot_setpoint),
           ("rotors", plot_rotors), ("follower", plot_follower), ("formation_area", plot_area),
           ("trajectories", plot_trajectories)]


def write_all(c: Collected, out: str | Path) -> list[tuple[Path, str]]:
    """Every figure as <out>/<name>.png; returns (path, note) with a note for absent data."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    return [fn(c, folder / f"{name}.png") for name, fn in FIGURES]
