"""`blimp-log metrics` (issues 9 and 7): the experiment's metrics (completed, average area, area
RMSE, ...) recomputed from a recorded trial with the experiment's own scoring (sitl/metrics.py
`evaluate`), so that they are the runner's numbers for the same flight. Two inputs:
- a trial's .tlog (`blimp-sitl experiment --tlog`) with the simulator's ground truth beside it
  (<name>.truth.csv): who leads, whom each blimp follows and whether its camera track is valid
  come from the ground station's estimate records (groundstation/app.py EstimateRecorder,
  component MAV_COMP_ID_LOG), positions and headings from the truth at the same control steps;
- the per-trial samples CSV (<name>.csv) that the experiment writes anyway.
Either way the course (waypoints_ne) comes from <name>.json beside it. A tlog that holds the
formation-mode records (fm_<k>) adds, per follower, its time in fallback (distance/bearing
following without an observable layout) and that time's share of its time in formation.
"""

from __future__ import annotations

import importlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mavlink_dialect
from blimpspec.truth import parse_camera_x, parse_collision, parse_pose
from tools.blimp_log.reader import NOT_A_TLOG, ReadReport, TlogReader

MAV_COMP_ID_LOG = 155          # the estimate records' component (groundstation/app.py)
_VALID = re.compile(r"^v_(\d+)_(\d+)$")
_MODE = re.compile(r"^fm_(\d+)$")
_LAYOUT = re.compile(r"^lo_(\d+)$")
FALLBACK = 0                   # fm_<k>: 0 fallback, 1 slot, 2 separating (app.py)


class MetricsUnavailable(RuntimeError):
    """The experiment's scoring code is not there, or the file cannot be scored."""


def _experiment():
    try:
        experiment = importlib.import_module("sitl.experiment")
        metrics = importlib.import_module("sitl.metrics")
        config = importlib.import_module("groundstation.config")
    except ImportError as e:
        raise MetricsUnavailable("not available until the experiment metrics exist (issue 7: "
                                 f"sitl/metrics.py, sitl/experiment.py): {e}") from e
    for module, name in ((experiment, "read_samples_csv"), (metrics, "evaluate"),
                         (metrics, "camera_distance_m"), (config, "sitl_config")):
        if not hasattr(module, name):
            raise MetricsUnavailable(f"not available: {module.__name__}.{name} is missing")
    return experiment, metrics, config


def is_samples_csv(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(10) == b"t_s,leader"


def beside(path: Path, suffix: str) -> Path:
    """<dir>/<name><suffix> for <dir>/<name>.<ext> (switch_1.tlog -> switch_1.truth.csv)."""
    return path.with_name(path.stem + suffix)


# ---- the trajectory from a tlog and its ground truth -------------------------------------------

@dataclass
class Steps:
    """The ground station's control steps as its estimate records give them, by time_boot_ms:
    the leader, per blimp that follows someone (target, track valid), per follower in
    formation its mode (fm_: 0 fallback, 1 slot, 2 separating), and whether the log has the
    layout records at all (lo_)."""
    leader: dict[int, int]
    follows: dict[int, dict[int, tuple[int, bool]]]
    report: ReadReport
    modes: dict[int, dict[int, int]] = field(default_factory=dict)
    layout_records: bool = False


def read_steps(tlog: Path, dialect: Any = None) -> Steps:
    reader = TlogReader(tlog, dialect if dialect is not None else mavlink_dialect.load())
    leader: dict[int, int] = {}
    follows: dict[int, dict[int, tuple[int, bool]]] = {}
    modes: dict[int, dict[int, int]] = {}
    layout = False
    for rec in reader:
        msg = rec.msg
        if msg.get_type() != "NAMED_VALUE_INT" or msg.get_srcComponent() != MAV_COMP_ID_LOG:
            continue
        ms = int(msg.time_boot_ms)
        if msg.name == "leader":
            leader[ms] = int(msg.value)
            follows.setdefault(ms, {})
        elif m := _VALID.match(msg.name):
            follows.setdefault(ms, {})[int(m.group(1))] = (int(m.group(2)), msg.value != 0)
        elif m := _MODE.match(msg.name):
            modes.setdefault(ms, {})[int(m.group(1))] = int(msg.value)
        elif not layout and _LAYOUT.match(msg.name):
            layout = True
    return Steps(leader, follows, reader.report, modes, layout or bool(modes))


def fallback_times(steps: Steps, durations) -> dict[int, dict[str, float | None]] | None:
    """Per follower (every blimp that followed another at some step): its time in formation
    (steps with an fm_ record: following with a valid track), its time in fallback within it
    (fm_ = 0), and the share [0-1] (None without time in formation). `durations`: how long each
    step stands for, in the order of the steps' times (sitl/metrics.py sample_durations of the
    trajectory, as for blind_s). None where the log has no layout records (recorded before
    them)."""
    if not steps.layout_records:
        return None
    times = sorted(steps.leader)
    followers = sorted({s for fol in steps.follows.values() for s in fol}
                       | {s for m in steps.modes.values() for s in m})
    out = {}
    for s in followers:
        formation = fallback = 0.0
        for ms, d in zip(times, durations, strict=True):
            mode = steps.modes.get(ms, {}).get(s)
            if mode is not None:
                formation += float(d)
                fallback += float(d) if mode == FALLBACK else 0.0
        out[s] = {"formation_s": formation, "fallback_s": fallback,
                  "fallback_share": fallback / formation if formation > 0 else None}
    return out


def read_truth(path: Path) -> tuple[dict[int, dict[int, tuple[float, float, float, float]]],
                                    float | None, int]:
    """blimp-sitl's truth CSV: {time_us: {sysid: (north, east, yaw, height)}} from its `pose`
    rows, the camera mount from a `# camera_x_m=` line (None when the file has none), and the
    contact starts between blimps (its `collision` rows; each blimp of a pair writes one)."""
    poses: dict[int, dict[int, tuple[float, float, float, float]]] = {}
    camera_x = None
    blimp_rows = 0
    with open(path, encoding="ascii", errors="replace") as f:
        for line in f:
            if line.startswith("#"):
                mount = parse_camera_x(line)
                camera_x = mount if mount is not None else camera_x
                continue
            pose = parse_pose(line)
            if pose is not None:
                poses.setdefault(pose.time_us, {})[pose.sysid] = (pose.north_m, pose.east_m,
                                                                  pose.yaw_rad, pose.height_m)
                continue
            hit = parse_collision(line)
            if hit is not None and hit.with_blimp:
                blimp_rows += 1
    return poses, camera_x, blimp_rows // 2


def trajectory_from_log(tlog: Path, truth: Path, camera_x_m: float | None = None):
    """(metrics.Trajectory, ReadReport): the runner's Trajectory rebuilt from a recorded trial.
    Sample times are the truth's time_us at the ground station's control steps (the estimate
    records' time_boot_ms, in ms), so they are the runner's sample times exactly."""
    import numpy as np

    experiment, metrics, _ = _experiment()
    steps = read_steps(tlog)
    if steps.report.damage == NOT_A_TLOG:
        raise MetricsUnavailable(f"{steps.report.damage_text()}: neither a trial .tlog nor a "
                                 "trial samples CSV (header 't_s,leader,...')")
    if not steps.leader:
        raise MetricsUnavailable(
            f"{tlog}: no estimate records (NAMED_VALUE_INT 'leader' and 'v_<obs>_<tgt>' from "
            f"component {MAV_COMP_ID_LOG}): who led and whether each follower's camera track "
            "was valid are not in this log; record the trial with `blimp-sitl experiment "
            "--tlog` (or a ground station with a session log)")
    if not truth.exists():
        raise MetricsUnavailable(
            f"no ground truth: {truth} not found (the metrics are defined on the true "
            "positions; `blimp-sitl experiment --tlog` writes <name>.truth.csv beside the "
            "tlog; or give it with --truth)")
    poses, cam_x, contact_starts = read_truth(truth)
    if camera_x_m is not None:
        cam_x = camera_x_m
    if cam_x is None:
        from sitl.params import SimParams

        cam_x = float(SimParams().camera.position_m[0])   # the simulator's camera mount
    at_ms: dict[int, int] = {}
    for t_us in poses:
        at_ms.setdefault(t_us // 1000, t_us)
    missing = [ms for ms in steps.leader if ms not in at_ms]
    if missing:
        raise MetricsUnavailable(
            f"{truth}: no ground-truth pose at {len(missing)} of the {len(steps.leader)} control "
            f"steps in {tlog.name} (first at {missing[0] / 1000:.3f} s): the truth must be "
            "written at the ground station's control steps, as `blimp-sitl experiment --tlog` "
            "writes it")
    times_us = [at_ms[ms] for ms in sorted(steps.leader)]
    order = tuple(sorted(poses[times_us[0]]))
    t, pos, leader, follows, valid, true_d, heights = [], [], [], [], [], [], []
    for ms, t_us in zip(sorted(steps.leader), times_us, strict=True):
        at = poses[t_us]
        if tuple(sorted(at)) != order:
            raise MetricsUnavailable(f"{truth}: at {t_us} us the poses are of blimps "
                                     f"{sorted(at)}, not {list(order)}")
        fol = steps.follows.get(ms, {})
        unknown = {steps.leader[ms], *fol, *(g for g, _ in fol.values())} - set(order) - {0}
        if unknown:
            raise MetricsUnavailable(f"{tlog.name}: at {ms / 1000:.3f} s the records name blimps "
                                     f"{sorted(unknown)} that the ground truth lacks")
        if steps.leader[ms] == 0:
            raise MetricsUnavailable(f"{tlog.name}: no leader at {ms / 1000:.3f} s (the "
                                     "metrics follow the blimp leading at each step)")
        t.append(t_us * 1e-6)
        pos.append([at[s][:2] for s in order])
        heights.append([at[s][3] for s in order])
        leader.append(steps.leader[ms])
        f_row, v_row, d_row = [], [], []
        for s in order:
            target, ok = fol.get(s, (0, True))
            f_row.append(target)
            v_row.append(ok if target else True)
            if target:
                me, it = at[s], at[target]
                d_row.append(metrics.camera_distance_m(me[0], me[1], me[2], it[0], it[1],
                                                       cam_x))
            else:
                d_row.append(math.nan)
        follows.append(f_row)
        valid.append(v_row)
        true_d.append(d_row)
    traj = metrics.Trajectory(np.array(t), np.array(pos), np.array(leader), np.array(follows),
                              np.array(valid, dtype=bool), np.array(true_d), order)
    contacts = {"collisions": contact_starts,
                "min_centre_distance_m": experiment.min_centre_distance_m(np.array(heights),
                                                                          traj.pos_m)}
    return traj, steps.report, contacts, fallback_times(steps, metrics.sample_durations(traj.t_s))


# ---- scoring ------------------------------------------------------------------------------------

def _course(path: Path, course_json: Path | None) -> tuple[Path, dict]:
    course_json = course_json or path.with_suffix(".json")
    if not course_json.exists():
        raise MetricsUnavailable(f"{course_json} not found: it gives the course (waypoints_ne; "
                                 "`blimp-sitl experiment` writes <name>.json for each trial)")
    return course_json, json.loads(course_json.read_text())


def trial_metrics(path: Path, course_json: Path | None = None,
                  truth: Path | None = None) -> tuple[dict, ReadReport | None]:
    """The metrics of one trial, as the experiment runner computes them (sitl.metrics.evaluate),
    from its samples CSV or its .tlog + ground truth; and the tlog's ReadReport (None for a
    CSV)."""
    experiment, metrics, config = _experiment()
    report, fallback = None, None
    if is_samples_csv(path):
        _, trial = _course(path, course_json)
        traj = experiment.read_samples_csv(path)
        source = "samples CSV"
    else:
        if truth is None:
            truth = beside(path, ".truth.csv")
            if not truth.exists() and path.with_name("truth.csv").exists():
                truth = path.with_name("truth.csv")
        traj, report, contacts, fallback = trajectory_from_log(path, truth)
        _, trial = _course(path, course_json)
        source = f"tlog + {truth.name}"
    d_setpoint_m = config.sitl_config(len(traj.order)).formation.d_setpoint_m
    arrive = (trial.get("variant") or {}).get("arrive_radius_m", metrics.ARRIVE_RADIUS_M)
    m = metrics.evaluate(traj, [tuple(w) for w in trial["waypoints_ne"]], d_setpoint_m,
                         arrive_radius_m=arrive)
    out = {"trial": trial.get("name", path.stem), "source": source,
           "samples": int(len(traj.t_s)), "d_setpoint_m": d_setpoint_m, **m.as_dict()}
    if report is not None:              # the ground truth has the contacts (a CSV has not)
        out.update(contacts)
    if fallback is not None:            # the formation-mode records (fm_<k>)
        out["fallback"] = {str(s): v for s, v in fallback.items()}
    return out, report


def format_text(m: dict) -> str:
    lines = [f"trial      {m['trial']}  ({m['source']}, {m['samples']} samples)",
             f"completed  {'yes' if m['completed'] else 'no: ' + m['why_not']}",
             f"average area  {m['average_area_m2']:.3f} m^2",
             f"area RMSE     {m['area_rmse_m2']:.3f} m^2 (against the pre-turn formation, "
             f"{m['reference_area_m2']:.3f} m^2)"]
    lines += [f"{k:24s} {v}" for k, v in m.items()
              if k not in ("trial", "source", "samples", "completed", "why_not",
                           "average_area_m2", "area_rmse_m2", "reference_area_m2", "fallback")]
    for s, f in (m.get("fallback") or {}).items():
        of = ("never in formation" if f["fallback_share"] is None else
              f"{100 * f['fallback_share']:.1f} % of its {f['formation_s']:.2f} s in formation")
        lines.append(f"fallback   blimp {s}: {f['fallback_s']:.2f} s, {of}")
    return "\n".join(lines) + "\n"
