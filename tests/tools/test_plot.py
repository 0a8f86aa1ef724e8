"""`blimp-log plot` (issue 9): every figure is written as a PNG; the series behind them are the
recorded values (checked against the frames decoded here); follower estimates and ground truth
are plotted when present, and a figure whose data is absent says so instead of failing."""

from __future__ import annotations

import csv
import struct
from array import array

import pytest

from tests.tools.conftest import run_cli
from tools.blimp_log import plot
from tools.blimp_log.reader import TlogReader

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ["height", "attitude", "setpoint", "rotors", "follower", "formation_area",
           "trajectories"]


def plot_notes(res) -> dict[str, str]:
    """{figure name: note} from the command's output lines `path  (note)`."""
    notes = {}
    for line in res.out.splitlines():
        path, _, note = line.partition("  (")
        notes[path.rsplit("/", 1)[-1].removesuffix(".png")] = note.removesuffix(")")
    return notes


def test_every_figure_is_a_png(host_flight, tmp_path):
    res = run_cli("plot", host_flight.path, "-o", tmp_path / "out")
    assert res.rc == 0, res.err
    notes = plot_notes(res)
    assert sorted(notes) == sorted(FIGURES)
    for name in FIGURES:
        assert (tmp_path / "out" / f"{name}.png").read_bytes()[:8] == PNG
    # the host flight has no estimates and no simulator: those figures say so
    assert {k for k, v in notes.items() if v} == {"follower", "formation_area", "trajectories"}
    assert "no follower estimates" in notes["follower"]
    assert "no simulator ground truth" in notes["trajectories"]


SERIES = [
    # (case, series key, the same values picked from the decoded frames)
    ("height_estimate", (1, "height_m"),
     lambda m: m.height_m if m.get_type() == "BLIMP_STATE" else None),
    ("front_rotor", (1, "rotor2"),
     lambda m: m.rotor[2] if m.get_type() == "BLIMP_STATE" else None),
    ("laser_range_in_m", (1, "range_m"),
     lambda m: m.current_distance / 100 if m.get_type() == "DISTANCE_SENSOR" else None),
    # targets only from setpoints in follower mode, filed under the blimp they are for
    ("height_target", (1, "sp_height_m"),
     lambda m: m.height_m if m.get_type() == "BLIMP_SETPOINT" and m.mode == 2 else None),
    ("yaw_from_attitude", (1, "att_yaw"),
     lambda m: m.yaw if m.get_type() == "ATTITUDE" else None),
]


@pytest.mark.parametrize("case,key,pick", SERIES, ids=[s[0] for s in SERIES])
def test_plotted_series_are_the_recorded_values(host_flight, decoded, dialect, case, key, pick):
    collected = plot.collect(TlogReader(host_flight.path, dialect))
    expected = [(d.t_us, v) for d in decoded if (v := pick(d.msg)) is not None]
    s = collected.series[key]
    assert list(s.v) == pytest.approx([v for _, v in expected], rel=1e-6)
    assert list(s.t) == pytest.approx([(t - decoded[0].t_us) / 1e6 for t, _ in expected])
    assert len(expected) > 10


def test_yaw_turn_is_in_the_attitude(host_flight, dialect):
    # the host flight turns right at 0.2 rad/s for 1 s: yaw ends near 0.2 rad
    collected = plot.collect(TlogReader(host_flight.path, dialect))
    assert max(collected.series[(1, "yaw_rad")].v) == pytest.approx(0.2, abs=0.02)


def truth_rows(path):
    with open(path) as f:
        return [r for r in csv.reader(line for line in f if not line.startswith("#"))
                if r[0] == "pose"]


def triangle_area(a, b, c) -> float:
    """Half the cross product of two edges [m^2]."""
    return abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) / 2


def test_sitl_truth_gives_trajectories_and_area(sitl_flight, dialect, tmp_path):
    assert sitl_flight.truth.exists()
    res = run_cli("plot", sitl_flight.path, "-o", tmp_path / "out")
    assert res.rc == 0, res.err
    notes = plot_notes(res)
    assert notes["trajectories"] == notes["formation_area"] == "ground truth from truth.csv"
    assert notes["follower"].startswith("no follower estimates")
    collected = plot.collect(TlogReader(sitl_flight.path, dialect))
    times, areas = plot.formation_area(collected)
    rows = truth_rows(sitl_flight.truth)
    at = {}
    for r in rows:
        at.setdefault(int(r[1]), {})[int(r[2])] = (float(r[3]), float(r[4]))
    common_times = sorted(t for t, pos in at.items() if set(pos) == {1, 2, 3})
    assert times == pytest.approx([t / 1e6 for t in common_times])
    for t_us, area in zip(common_times, areas, strict=True):
        pos = at[t_us]
        assert area == pytest.approx(triangle_area(pos[1], pos[2], pos[3]), abs=1e-9)
    assert areas[-1] > areas[0]          # blimp 1 flew out of the initial line


def test_area_is_the_experiments_definition():
    # sitl/metrics.py formation_area: four blimps give the mean of the consecutive triangles
    # (1,2,3) of area 1 and (2,3,4) of area 3 -> 2 m^2 (the polygon 1-2-3-4 crosses itself and
    # its shoelace area would be 0)
    c = plot.Collected()
    for sysid, (x, y) in {1: (0.0, 0.0), 2: (2.0, 0.0), 3: (0.0, 1.0), 4: (2.0, 3.0)}.items():
        c.truth[sysid] = (array("d", [0.0, 0.5]), array("d", [x, x]), array("d", [y, y]))
    c.truth[4][0][1] = 0.6                 # blimp 4 has no pose at 0.5 s: that time is skipped
    times, areas = plot.formation_area(c)
    assert times == [0.0] and areas == pytest.approx([2.0])


def test_missing_truth_file_is_named(host_flight, tmp_path):
    res = run_cli("plot", host_flight.path, "-o", tmp_path, "--truth", tmp_path / "nope.csv")
    assert res.rc == 0
    assert f"{tmp_path / 'nope.csv'} not found" in plot_notes(res)["trajectories"]


def test_follower_estimates_are_plotted(tmp_path, dialect):
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    path = tmp_path / "estimates.tlog"
    with open(path, "wb") as f:
        for k in range(20):
            for name, value in ((b"d_2_1", 1.5 + 0.01 * k), (b"psi_2_1", -0.1 * k)):
                frame = mav.named_value_float_encode(k * 100, name, value).pack(mav)
                f.write(struct.pack(">Q", 1_767_225_600_000_000 + k * 100_000) + frame)
    res = run_cli("plot", path, "-o", tmp_path / "out")
    assert plot_notes(res)["follower"] == ""
    collected = plot.collect(TlogReader(path, dialect))
    # filed under the observer (2), named for the target (1)
    assert list(collected.series[(2, "est_d_1")].v) == pytest.approx(
        [1.5 + 0.01 * k for k in range(20)])
    assert list(collected.series[(2, "est_psi_1")].v) == pytest.approx(
        [-0.1 * k for k in range(20)])


def test_long_series_are_decimated(monkeypatch):
    monkeypatch.setattr(plot, "MAX_POINTS", 100)
    s = plot.Series()
    for k in range(1000):
        s.add(float(k), float(k))
    assert len(s) < 100
    assert list(s.t) == [float(k) for k in range(0, 1000, 16)]   # every 16th kept after 4 halvings
