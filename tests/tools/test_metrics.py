"""`blimp-log metrics` gives the experiment runner's numbers for the same flight (issues 9, 7).
One real lockstep trial of `blimp-sitl experiment --tlog` (firmware in the loop, the ground-station
pipeline) is scored three ways: by the runner (<name>.json), by blimp-log from the trial's .tlog
and the simulator's ground truth beside it (<name>.truth.csv), and by blimp-log from the per-trial
samples CSV. The tlog's sample times are the runner's (truth time_us at the control steps the
estimate records name) and the truth is written exactly, so the tlog route agrees to float
rounding; the CSV route agrees to the CSV's precision (times to 1 ms, positions to 0.1 mm). A small
hand-made log (the trajectory of tests/experiment/data/small_trial.csv) checks the tlog route
against values computed by hand; bad inputs are refused with what is missing."""

from __future__ import annotations

import csv
import json
import math
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_dialect import REPO_ROOT as REPO
from tests.tools.conftest import run_cli

pytest.importorskip("sitl.experiment", reason="the experiment runner (issue 7) is not built")

SMALL = REPO / "tests" / "experiment" / "data" / "small_trial.csv"
EPOCH_US = 1_767_225_600 * 10**6


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """(out folder, trial name, the runner's <name>.json) of one seeded trial with --tlog."""
    out = tmp_path_factory.mktemp("experiment")
    proc = subprocess.run([sys.executable, "-m", "sitl.experiment", "--trials", "1", "--switch",
                           "on", "--seed", "1", "--jobs", "1", "--plots", "0", "--tlog",
                           "--out", str(out)], cwd=REPO, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    name = "switch_1"
    return out, name, json.loads((out / f"{name}.json").read_text())


def test_a_recorded_trial_writes_its_tlog_and_truth(trial):
    out, name, _ = trial
    assert (out / f"{name}.tlog").stat().st_size > 100_000
    assert (out / f"{name}.truth.csv").read_text().startswith("# blimp-sitl ground truth")


def test_the_tlog_holds_the_switch_timeline(trial, dialect):
    """The pending records (docs/mavlink-tools.md) span each switch the runner's JSON lists:
    the first at the request, the last one step before the leader record changes."""
    from tools.blimp_log.reader import TlogReader

    out, name, result = trial
    pending: dict[int, int] = {}
    handover: dict[int, int] = {}
    leader: dict[int, int] = {}
    for rec in TlogReader(out / f"{name}.tlog", dialect):
        m = rec.msg
        if m.get_type() == "NAMED_VALUE_INT":
            book = {"pending": pending, "handover": handover, "leader": leader}.get(m.name)
            if book is not None:
                book[m.time_boot_ms] = m.value
    timeline = [e for e in result["switch_timeline"] if e["switched_s"] is not None]
    assert timeline and set(handover) == set(pending)
    for e in timeline:
        span = sorted(ms for ms, v in pending.items() if v == e["new_leader"]
                      and e["requested_s"] * 1000 - 1 <= ms < e["switched_s"] * 1000 + 1)
        assert span[0] == pytest.approx(e["requested_s"] * 1000, abs=1)
        after = min(ms for ms in leader if ms > span[-1])
        assert leader[after] == e["new_leader"] and leader[span[-1]] != e["new_leader"]
    assert any(handover.values())          # the ground station turned the old leader


# every metric sitl.metrics.evaluate computes; the tlog route must give the runner's value to
# float rounding (relative 1e-12: in practice the same bits)
TLOG_AGREE = ["completed", "why_not", "switches", "acquired_s", "waypoint_s", "average_area_m2",
              "reference_area_m2", "area_rmse_m2", "area_std_m2", "distance_error_rms_m",
              "distance_error_mean_m", "blind_s", "longest_gap_s", "longest_reacquire_s",
              "end_goal_distance_m", "end_formation_m",
              # contacts, from the truth's collision rows and poses (docs/experiment.md)
              "collisions", "min_centre_distance_m"]


@pytest.mark.parametrize("key", TLOG_AGREE)
def test_tlog_metrics_are_the_runners(trial, key):
    out, name, runner = trial
    res = run_cli("metrics", "--json", out / f"{name}.tlog")
    assert res.rc == 0, res.err
    ours = json.loads(res.out)
    assert ours["source"] == f"tlog + {name}.truth.csv"
    if isinstance(runner[key], (bool, str, int)):
        assert ours[key] == runner[key]
    else:
        assert ours[key] == pytest.approx(runner[key], rel=1e-12, abs=0, nan_ok=True)


def test_recording_does_not_change_the_trial(tmp_path):
    # --tlog is opt-in and only writes: a short trial flown with and without it is the same
    import numpy as np

    from sitl import experiment as ex

    spec = ex.TrialSpec(3, True, ex.Variant(time_limit_s=18.0))
    plain = ex.run_trial(spec)
    recorded = ex.run_trial(ex.TrialSpec(3, True, spec.variant, record_dir=str(tmp_path)))
    assert (tmp_path / "switch_3.tlog").exists() and (tmp_path / "switch_3.truth.csv").exists()
    assert json.dumps(recorded.metrics, default=float) == json.dumps(plain.metrics, default=float)
    assert np.array_equal(recorded.columns["pos_m"], plain.columns["pos_m"])
    assert recorded.swarm_log == plain.swarm_log


def test_tlog_fallback_time_is_what_the_records_say(trial, dialect):
    # the followers' time in fallback, counted here from the fm_ records on their own: the
    # control steps are 50 ms apart (20 Hz, time_boot_ms in ms), so each record stands for
    # 0.05 s within one step's rounding
    from tools.blimp_log.reader import TlogReader

    out, name, _ = trial
    m = json.loads(run_cli("metrics", "--json", out / f"{name}.tlog").out)
    count: dict[str, list[int]] = {}
    for rec in TlogReader(out / f"{name}.tlog", dialect):
        msg = rec.msg
        if msg.get_type() == "NAMED_VALUE_INT" and msg.name.startswith("fm_"):
            c = count.setdefault(msg.name[3:], [0, 0])
            c[0] += 1
            c[1] += msg.value == 0
    assert set(m["fallback"]) >= set(count) and len(count) >= 2
    for s, (steps, fallback) in count.items():
        f = m["fallback"][s]
        assert f["formation_s"] == pytest.approx(0.05 * steps, abs=0.002 * steps)
        assert f["fallback_s"] == pytest.approx(0.05 * fallback, abs=0.002 * steps)
        assert f["fallback_share"] == pytest.approx(fallback / steps, abs=0.05)
        # each follower of the first leader starts in fallback (nothing placed yet), and the
        # layout places it; the first leader (blimp 1) follows only after a switch, placed by
        # then (the layout's reference until that switch)
        if s != "1":
            assert 0.0 < f["fallback_s"] < f["formation_s"]
        else:
            assert f["fallback_s"] < f["formation_s"]


def test_the_trial_is_a_real_flight(trial):
    # guards against agreeing on an empty trial: the formation formed and the leader flew on
    _, _, runner = trial
    assert runner["acquired_s"] < 15.0 and math.isfinite(runner["waypoint_s"][0])
    assert runner["average_area_m2"] > 0.1 and runner["switches"] >= 1


CSV_AGREE = [
    # (case, metric, absolute tolerance from the CSV's precision; 0: must be equal)
    ("completed", "completed", 0),
    ("why_not", "why_not", 0.1),   # its times printed to 0.1 s from times written to 1 ms
    ("switches", "switches", 0),
    ("acquired", "acquired_s", 1e-3),                  # times to 1 ms
    ("average_area", "average_area_m2", 1e-3),         # 0.05 mm position error on ~2 m sides
    ("reference_area", "reference_area_m2", 1e-3),
    ("area_rmse", "area_rmse_m2", 1e-3),
    ("distance_error", "distance_error_rms_m", 1e-4),  # distances to 0.1 mm
    ("blind_time", "blind_s", 1e-3),                   # samples on 10 ms steps, written to 1 ms
    ("end_goal_distance", "end_goal_distance_m", 1e-4),
    ("end_formation", "end_formation_m", 1e-4),
]


@pytest.mark.parametrize("case,key,tol", CSV_AGREE, ids=[a[0] for a in CSV_AGREE])
def test_csv_metrics_are_the_runners(trial, case, key, tol):
    out, name, runner = trial
    res = run_cli("metrics", "--json", out / f"{name}.csv")
    assert res.rc == 0, res.err
    ours = json.loads(res.out)
    if tol == 0:
        assert ours[key] == runner[key]
    elif isinstance(runner[key], str):   # the same words, numbers within the tolerance
        number = r"\d+(?:\.\d+)?"
        assert re.sub(number, "#", ours[key]) == re.sub(number, "#", runner[key])
        assert [float(x) for x in re.findall(number, ours[key])] == pytest.approx(
            [float(x) for x in re.findall(number, runner[key])], abs=tol + 1e-9)
    else:
        assert ours[key] == pytest.approx(runner[key], abs=tol)


def test_text_names_completion_and_area(trial):
    out, name, runner = trial
    res = run_cli("metrics", out / f"{name}.tlog")
    assert f"average area  {runner['average_area_m2']:.3f} m^2" in res.out
    assert ("completed  yes" if runner["completed"] else "completed  no") in res.out


def test_plot_draws_the_trial_from_its_own_truth(trial, dialect, tmp_path):
    # `blimp-log plot` finds <name>.truth.csv beside the tlog; its formation area is the
    # runner's (the same sitl/metrics.py function; the CSV's area column has 5 decimals)
    from tools.blimp_log import plot
    from tools.blimp_log.reader import TlogReader

    out, name, _ = trial
    res = run_cli("plot", out / f"{name}.tlog", "-o", tmp_path)
    assert res.rc == 0, res.err
    assert f"formation_area.png  (ground truth from {name}.truth.csv)" in res.out
    assert "follower.png\n" in res.out                          # estimates present, no note
    times, areas = plot.formation_area(plot.collect(TlogReader(out / f"{name}.tlog", dialect)))
    with open(out / f"{name}.csv", newline="") as f:
        runner = [float(r["area_m2"]) for r in csv.DictReader(f)]
    assert len(areas) == len(runner) > 100
    assert areas == pytest.approx(runner, abs=6e-6)


# ---- a small log by hand ------------------------------------------------------------------------

# the small log's formation modes (fm_<k>: 0 fallback, 1 slot, 2 separating) by second, written
# only while the follower's track is valid (blimp 2 is blind at t=3,4, blimp 3 at t=6)
SMALL_MODES = {2: [0, 0, 0, None, None, 1, 1, 2, 1, 1],
               3: [0, 0, 0, 0, 0, 2, None, 0, 1, 1]}


def write_small_log(folder: Path, dialect, camera_x_m: float = 0.0, truth: bool = True,
                    modes: bool = False) -> Path:
    """tests/experiment/data/small_trial.csv as a recorded trial: its samples as estimate records
    (NAMED_VALUE_INT leader and v_<obs>_<tgt>, NAMED_VALUE_FLOAT d_/psi_) of system 255,
    component 155 in small.tlog; its positions, every blimp facing north (yaw 0), as small.truth.csv
    (camera camera_x_m ahead of the centre); its course in small.json. modes: with the leader's
    layout record (lo_1) and the followers' SMALL_MODES (fm_<k>)."""
    with open(SMALL, newline="") as f:
        rows = list(csv.DictReader(f))
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=155)
    tlog = folder / "small.tlog"
    lines = ["# blimp-sitl ground truth\n", f"# camera_x_m={camera_x_m!r}\n"]
    with open(tlog, "wb") as f:
        for r in rows:
            t_us = round(float(r["t_s"]) * 1e6)
            ms = t_us // 1000
            msgs = [mav.named_value_int_encode(ms, b"leader", int(r["leader"]))]
            for s in (1, 2, 3):
                tgt = int(r[f"follows{s}"])
                lines.append(f"pose,{t_us},{s},{r[f'n{s}_m']},{r[f'e{s}_m']},-1.2,0,0,0.0,"
                             "0,0,0,0,0,0,0,0,0,0\n")
                if tgt:
                    msgs.append(mav.named_value_int_encode(ms, f"v_{s}_{tgt}".encode(),
                                                           int(r[f"valid{s}"])))
                    msgs.append(mav.named_value_float_encode(ms, f"d_{s}_{tgt}".encode(),
                                                             float(r[f"est_d{s}_m"])))
                if modes and s == 1:
                    msgs.append(mav.named_value_int_encode(ms, b"lo_1", 2))
                mode = SMALL_MODES[s][round(t_us / 1e6)] if modes and s in SMALL_MODES else None
                if mode is not None:
                    assert int(r[f"valid{s}"]) == 1
                    msgs.append(mav.named_value_int_encode(ms, f"fm_{s}".encode(), mode))
            for m in msgs:
                f.write(struct.pack(">Q", EPOCH_US + t_us) + m.pack(mav))
    if truth:
        (folder / "small.truth.csv").write_text("".join(lines))
    (folder / "small.json").write_text(json.dumps(
        {"name": "small", "waypoints_ne": [[5.0, 0.0], [7.0, 0.0], [9.0, 0.0]],
         "variant": {"arrive_radius_m": 0.6}}))
    return tlog


def test_small_log_matches_the_hand_computation(tmp_path, dialect):
    tlog = write_small_log(tmp_path, dialect)
    res = run_cli("metrics", "--json", tlog)
    assert res.rc == 0, res.err
    m = json.loads(res.out)
    assert m["samples"] == 10
    # waypoint j at t=5: window from max(5 - 6, acquired 0) = 0, all 10 samples; areas 2 w
    # [1, 1, 1, 1, 1, 2, 1.5, 1, 1, 1]; reference: t = 0..4 -> 1.0
    assert m["reference_area_m2"] == pytest.approx(1.0)
    assert m["average_area_m2"] == pytest.approx(11.5 / 10)
    assert m["area_rmse_m2"] == pytest.approx(math.sqrt((1.0 + 0.25) / 10))
    # true distance, camera at the centre: followers 2 m behind, w aside: sqrt(4 + w^2), both
    # followers alike; w = 0.5 on 8 samples, 1.0 at t=5, 0.75 at t=6; error against 1.5 m
    e = [math.sqrt(4.25) - 1.5] * 16 + [math.sqrt(5.0) - 1.5] * 2 + [math.sqrt(4.5625) - 1.5] * 2
    assert m["distance_error_rms_m"] == pytest.approx(math.sqrt(sum(x * x for x in e) / 20))
    # validity from the v_ records: blimp 2 blind at t=3,4 (2 s), blimp 3 at t=6 (1 s)
    assert m["blind_s"] == pytest.approx(3.0) and m["longest_gap_s"] == pytest.approx(2.0)
    assert m["waypoint_s"] == [5.0, 7.0, 9.0] and m["switches"] == 0
    assert m["completed"] is True


def test_small_log_fallback_time_is_the_hand_computation(tmp_path, dialect):
    tlog = write_small_log(tmp_path, dialect, modes=True)
    res = run_cli("metrics", "--json", tlog)
    assert res.rc == 0, res.err
    fb = json.loads(res.out)["fallback"]
    # 1 s steps (the last: the median step, 1 s); blimp 2 in formation 8 s (blind 2), fallback
    # at t=0-2; blimp 3 in formation 9 s (blind 1), fallback at t=0-4 and t=7 (separating is
    # not fallback)
    assert fb == {"2": {"formation_s": 8.0, "fallback_s": 3.0, "fallback_share": 3 / 8},
                  "3": {"formation_s": 9.0, "fallback_s": 6.0, "fallback_share": 6 / 9}}
    text = run_cli("metrics", tlog).out
    assert "fallback   blimp 2: 3.00 s, 37.5 % of its 8.00 s in formation" in text
    assert "fallback   blimp 3: 6.00 s, 66.7 % of its 9.00 s in formation" in text


def test_a_log_without_layout_records_has_no_fallback_time(tmp_path, dialect):
    # recorded before the records: not "0 s in fallback", no number at all
    m = json.loads(run_cli("metrics", "--json", write_small_log(tmp_path, dialect)).out)
    assert "fallback" not in m


def test_small_log_camera_mount_is_read_from_the_truth(tmp_path, dialect):
    # the camera 0.5 m ahead (north) of each follower: 1.5 m behind the leader instead of 2
    tlog = write_small_log(tmp_path, dialect, camera_x_m=0.5)
    m = json.loads(run_cli("metrics", "--json", tlog).out)
    e = [math.sqrt(1.5**2 + 0.25) - 1.5] * 16 + [math.sqrt(1.5**2 + 1.0) - 1.5] * 2 \
        + [math.sqrt(1.5**2 + 0.5625) - 1.5] * 2
    assert m["distance_error_rms_m"] == pytest.approx(math.sqrt(sum(x * x for x in e) / 20))


# ---- what cannot be scored ----------------------------------------------------------------------

def test_a_tlog_without_estimate_records_is_refused(host_flight):
    res = run_cli("metrics", host_flight.path)
    assert res.rc == 3
    assert "no estimate records" in res.err and "Traceback" not in res.err


def test_a_tlog_without_truth_is_refused(tmp_path, dialect):
    tlog = write_small_log(tmp_path, dialect, truth=False)
    res = run_cli("metrics", tlog)
    assert res.rc == 3
    assert f"no ground truth: {tmp_path / 'small.truth.csv'} not found" in res.err


def test_truth_at_other_times_is_refused(tmp_path, dialect):
    tlog = write_small_log(tmp_path, dialect)
    other = tmp_path / "other.csv"
    other.write_text("pose,500000,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n")
    res = run_cli("metrics", tlog, "--truth", other)
    assert res.rc == 3
    assert "no ground-truth pose at 10 of the 10 control steps" in res.err


def test_a_file_that_is_neither_is_refused(tmp_path):
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"hello, this is not a log at all" * 4)
    res = run_cli("metrics", junk)
    assert res.rc == 3
    assert "neither a trial .tlog nor a trial samples CSV" in res.err
