"""`blimp-log metrics` (issues 9 and 7): the experiment's metrics (completed, average area, area
RMSE, ...) recomputed from a recorded trial with the experiment's own scoring (sitl/metrics.py),
so that they are the runner's numbers for the same flight. The input is the per-trial samples CSV
that `blimp-sitl experiment` writes (<name>.csv, with <name>.json beside it for the course): a
.tlog alone lacks the ground truth and the camera-track validity that the metrics are defined on.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path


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
                         (config, "sitl_config")):
        if not hasattr(module, name):
            raise MetricsUnavailable(f"not available: {module.__name__}.{name} is missing")
    return experiment, metrics, config


def is_samples_csv(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(10) == b"t_s,leader"


def trial_metrics(samples_csv: Path, course_json: Path | None = None) -> dict:
    """The metrics of one trial, as the experiment runner computes them (sitl.metrics.evaluate)."""
    experiment, metrics, config = _experiment()
    if not is_samples_csv(samples_csv):
        raise MetricsUnavailable(
            f"{samples_csv}: not a trial samples CSV (header 't_s,leader,...'); a .tlog holds "
            "neither the ground truth nor the camera-track validity the metrics need: score the "
            "<name>.csv that `blimp-sitl experiment` writes for each trial")
    course_json = course_json or samples_csv.with_suffix(".json")
    if not course_json.exists():
        raise MetricsUnavailable(f"{course_json} not found: it gives the course (waypoints_ne)")
    trial = json.loads(course_json.read_text())
    traj = experiment.read_samples_csv(samples_csv)
    d_setpoint_m = config.sitl_config(len(traj.order)).formation.d_setpoint_m
    m = metrics.evaluate(traj, [tuple(w) for w in trial["waypoints_ne"]], d_setpoint_m)
    return {"trial": trial.get("name", samples_csv.stem), "d_setpoint_m": d_setpoint_m,
            **m.as_dict()}


def format_text(m: dict) -> str:
    lines = [f"trial      {m['trial']}",
             f"completed  {'yes' if m['completed'] else 'no: ' + m['why_not']}",
             f"average area  {m['average_area_m2']:.3f} m^2",
             f"area RMSE     {m['area_rmse_m2']:.3f} m^2 (against the pre-turn formation, "
             f"{m['reference_area_m2']:.3f} m^2)"]
    lines += [f"{k:24s} {v}" for k, v in m.items()
              if k not in ("trial", "completed", "why_not", "average_area_m2", "area_rmse_m2",
                           "reference_area_m2")]
    return "\n".join(lines) + "\n"
