"""`blimp-log metrics` gives the experiment runner's numbers for the same flight (issues 9, 7): one
real lockstep trial of `blimp-sitl experiment` (firmware in the loop, the ground-station
pipeline), then its per-trial samples CSV scored by blimp-log and compared with the runner's own
<name>.json. The CSV holds times to 1 ms and positions and distances to 0.1 mm, which bounds how
far recomputed values can be from the runner's full-precision ones."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavlink_dialect import REPO_ROOT as REPO
from tests.tools.conftest import run_cli

pytest.importorskip("sitl.experiment", reason="the experiment runner (issue 7) is not built")


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiment")
    proc = subprocess.run([sys.executable, "-m", "sitl.experiment", "--trials", "1", "--switch",
                           "on", "--jobs", "1", "--plots", "0", "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (csv_path,) = [p for p in out.glob("*.csv") if p.name != "trials.csv"]
    return csv_path, json.loads(csv_path.with_suffix(".json").read_text())


AGREE = [
    # (case, metric, absolute tolerance from the CSV's precision; 0: must be equal)
    ("completed", "completed", 0),
    ("why_not", "why_not", 0),
    ("switches", "switches", 0),
    ("acquired", "acquired_s", 1e-3),                  # times to 1 ms
    ("average_area", "average_area_m2", 1e-3),         # 0.05 mm position error on ~2 m sides
    ("reference_area", "reference_area_m2", 1e-3),
    ("area_rmse", "area_rmse_m2", 1e-3),
    ("distance_error", "distance_error_rms_m", 1e-4),  # distances to 0.1 mm
    ("blind_time", "blind_s", 1e-3),                   # samples on 10 ms steps, written to 1 ms
    ("end_goal_distance", "end_goal_distance_m", 1e-4),
]


@pytest.mark.parametrize("case,key,tol", AGREE, ids=[a[0] for a in AGREE])
def test_metrics_are_the_runners(trial, case, key, tol):
    csv_path, runner = trial
    res = run_cli("metrics", "--json", csv_path)
    assert res.rc == 0, res.err
    ours = json.loads(res.out)
    if tol == 0:
        assert ours[key] == runner[key]
    else:
        assert ours[key] == pytest.approx(runner[key], abs=tol)


def test_text_names_completion_and_area(trial):
    csv_path, runner = trial
    res = run_cli("metrics", csv_path)
    assert f"average area  {runner['average_area_m2']:.3f} m^2" in res.out
    assert ("completed  yes" if runner["completed"] else "completed  no") in res.out


def test_a_tlog_cannot_be_scored(host_flight):
    res = run_cli("metrics", host_flight.path)
    assert res.rc == 3
    assert "not a trial samples CSV" in res.err
