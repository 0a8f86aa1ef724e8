"""The experiment's parts that need no simulator: the course and the random initial formation,
the runners (inline, local processes, a Dask LocalCluster) on the cheap synthetic trial, the
Table I printout, the per-trial CSV/JSON/PNG outputs and the command line's argument checks."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from sitl import experiment as ex
from sitl import metrics


def _headings(c: ex.Course) -> list[float]:
    pts = np.array([c.start_ne] + c.waypoints_ne)
    d = np.diff(pts, axis=0)
    return [math.atan2(e, n) for n, e in d]


@pytest.mark.parametrize("turns, signs", [("RR", (1, 1)), ("LL", (-1, -1)), ("RL", (1, -1)),
                                          ("LR", (-1, 1))])
def test_course_has_two_turns_of_the_asked_angle_and_direction(turns, signs):
    v = ex.Variant(turns=turns, legs_m=(4.5, 3.0, 3.0))
    c = ex.course(v)
    h = _headings(c)
    for k in range(2):
        turn = (h[k + 1] - h[k] + math.pi) % (2 * math.pi) - math.pi
        # NED yaw grows clockwise: a right turn is +90 deg
        assert turn == pytest.approx(signs[k] * math.pi / 2)
    legs = np.linalg.norm(np.diff(np.array([c.start_ne] + c.waypoints_ne), axis=0), axis=1)
    assert legs == pytest.approx([4.5, 3.0, 3.0])
    pts = np.array([c.start_ne] + c.waypoints_ne)
    assert pts[:, 0].min() >= ex.MARGIN_M and pts[:, 0].max() <= 12.0 - ex.MARGIN_M
    assert pts[:, 1].min() >= ex.MARGIN_M and pts[:, 1].max() <= 8.0 - ex.MARGIN_M


def test_course_that_cannot_fit_the_room_is_refused():
    with pytest.raises(ValueError, match="does not fit"):
        ex.course(ex.Variant(turns="RL", legs_m=(8.0, 3.0, 8.0)))
    with pytest.raises(ValueError, match="two of L/R"):
        ex.course(ex.Variant(turns="RX"))


def test_initial_formation_is_random_seeded_and_behind_the_leader():
    c = ex.course(ex.Variant())
    a = ex.initial_formation(c, 2, np.random.default_rng(5))
    b = ex.initial_formation(c, 2, np.random.default_rng(5))
    other = ex.initial_formation(c, 2, np.random.default_rng(6))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.allclose(a[0], other[0])
    pos, yaw = a
    assert pos[0, :2] == pytest.approx(c.start_ne) and yaw[0] == pytest.approx(c.heading_rad)
    fwd = np.array([math.cos(c.heading_rad), math.sin(c.heading_rad)])
    for k in (1, 2):
        rel = pos[k, :2] - pos[0, :2]
        assert rel @ fwd < 0                                  # behind the leader
        to_leader = math.atan2(-rel[1], -rel[0])
        off = (yaw[k] - to_leader + math.pi) % (2 * math.pi) - math.pi
        assert abs(off) <= math.radians(20) + 1e-9            # facing it: in the camera's view
        assert 1.0 <= -pos[k, 2] <= 1.4
    assert np.linalg.norm(pos[1, :2] - pos[2, :2]) > 1.1


@pytest.mark.parametrize("followers", [3, 5])
def test_initial_formation_places_four_and_six_blimps_for_every_seed(followers):
    # before the wider ranks, 38 of seeds 401-440 could not place six blimps (a RuntimeError)
    c = ex.course(ex.Variant())
    for seed in range(401, 441):
        pos, _ = ex.initial_formation(c, followers, ex._formation_rng(seed))
        ne = pos[:, :2]
        d = np.linalg.norm(ne[:, None] - ne[None, :], axis=2)[np.triu_indices(followers + 1, 1)]
        assert d.min() > 1.1
        assert (ne >= ex.WALL_CLEARANCE_M).all() and (ne[:, 0] <= 12.0 - ex.WALL_CLEARANCE_M).all()
        assert (ne[:, 1] <= 8.0 - ex.WALL_CLEARANCE_M).all()


def test_an_initial_formation_that_does_not_fit_is_a_clear_error():
    c = ex.course(ex.Variant())
    with pytest.raises(ex.FormationError, match="no room for the initial formation of 11"):
        ex.initial_formation(c, 11, ex._formation_rng(1), room_length_m=7.0, room_width_m=4.0)


def test_a_course_is_centred_in_the_room_it_names():
    lab, hall = ex.course(ex.Variant()), ex.course(ex.Variant(room="hall"))
    for c, room in ((lab, ex.room_preset("lab")), (hall, ex.room_preset("hall"))):
        pts = np.array([c.start_ne] + c.waypoints_ne)
        centre = (pts.min(0) + pts.max(0)) / 2
        assert 0 < pts.min() and (pts[:, 0] < room.length_m).all() and \
            (pts[:, 1] < room.width_m).all()
        # the same course, shifted: the legs and turns do not depend on the room
        assert np.allclose(pts - pts[0], np.array([lab.start_ne] + lab.waypoints_ne)
                           - np.array(lab.start_ne))
        assert abs(centre[0] - room.length_m / 2) < 2.0 and abs(centre[1] - room.width_m / 2) < 2.0
    big = ex.Variant(legs_m=(14.0, 8.0, 8.0), room="hall")       # a course for a big formation
    ex.course(big)
    with pytest.raises(ValueError, match="does not fit the 12 m x 8 m room"):
        ex.course(ex.Variant(legs_m=big.legs_m))
    pos, _ = ex.initial_formation(ex.course(big), 9, ex._formation_rng(1), **ex._room_size(big))
    hall = ex.room_preset("hall")
    assert (pos[:, :2] >= ex.WALL_CLEARANCE_M).all() and \
        (pos[:, 0] <= hall.length_m - ex.WALL_CLEARANCE_M).all()
    c = ex.course(big)
    assert np.ptp(np.array([c.start_ne] + c.waypoints_ne), axis=0).max() > 12.0


def test_an_unknown_room_is_a_clear_error(capsys):
    with pytest.raises(ValueError, match="unknown room 'gym'; known: hall, lab"):
        ex.course(ex.Variant(room="gym"))
    with pytest.raises(SystemExit) as stop:
        ex.main(["--room", "gym", "--trials", "1"])
    assert stop.value.code == 2 and "invalid choice: 'gym'" in capsys.readouterr().err


def test_paired_specs_use_the_same_seeds():
    specs = ex.specs_for(3, 10, "both", ex.Variant())
    assert [(s.seed, s.switch) for s in specs] == [(10, True), (11, True), (12, True),
                                                   (10, False), (11, False), (12, False)]
    assert [s.switch for s in ex.specs_for(2, 0, "off", ex.Variant())] == [False, False]


def test_the_manual_condition_is_the_papers_handover_on_the_same_seeds():
    specs = ex.specs_for(2, 5, "all", ex.Variant())
    assert [s.name for s in specs] == ["switch_5", "switch_6", "manual_5", "manual_6",
                                       "noswitch_5", "noswitch_6"]
    assert [(s.switch, s.handover) for s in specs if s.condition == "manual"] == \
        [(True, "operator")] * 2


def test_progress_bar_counts_to_the_total():
    out = io.StringIO()
    bar = ex.Progress(2, stream=out)
    bar.step()
    bar.step()
    text = out.getvalue()
    assert "1/2" in text and "2/2" in text and text.endswith("\n")


def _specs(n=3):
    return ex.specs_for(n, 1, "both", ex.Variant())


def test_local_processes_give_the_inline_results_in_order():
    specs = _specs()
    inline = ex.run_many(specs, ex.synthetic_trial, jobs=1, progress=False)
    pooled = ex.run_many(specs, ex.synthetic_trial, jobs=2, progress=False)
    assert [r.spec for r in pooled] == specs
    assert [r.metrics for r in pooled] == [r.metrics for r in inline]


def test_dask_cluster_mode_gives_the_same_results():
    distributed = pytest.importorskip("distributed")
    specs = _specs(2)
    inline = ex.run_many(specs, ex.synthetic_trial, jobs=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = ex.run_many(specs, ex.synthetic_trial, cluster=cluster.scheduler_address,
                             progress=False)
    assert [r.spec for r in remote] == specs
    assert [r.metrics for r in remote] == [r.metrics for r in inline]


def test_outputs_table_and_csv_round_trip(tmp_path):
    results = ex.run_many(_specs(), ex.synthetic_trial, jobs=1, progress=False)
    ex.write_outputs(results, tmp_path, plots=1)
    rows = (tmp_path / "trials.csv").read_text().splitlines()
    assert rows[0].startswith("name,seed,switch,condition,completed") and len(rows) == 1 + 6
    summary = json.loads((tmp_path / "summary.json").read_text())
    k = sum(r.metrics["completed"] for r in results if r.spec.switch)
    assert summary["conditions"]["switch"]["completed"] == k
    assert summary["conditions"]["switch"]["rate_ci95"] == pytest.approx(
        list(metrics.wilson_interval(k, 3)))
    assert summary["paired"]["pairs"] == 3
    # one plot per condition, and it is a PNG
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["noswitch_1.png", "switch_1.png"]
    assert (tmp_path / "switch_1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the per-trial CSV scores the same as the trial did
    r = results[0]
    back = ex.read_samples_csv(tmp_path / f"{r.spec.name}.csv")
    again = metrics.evaluate(back, r.course.waypoints_ne, 1.5)
    assert again.area_rmse_m2 == pytest.approx(r.metrics["area_rmse_m2"], abs=1e-3)
    assert again.completed == r.metrics["completed"]
    per = json.loads((tmp_path / f"{r.spec.name}.json").read_text())
    assert per["seed"] == 1 and per["switch"] is True
    text = ex.table(results)
    assert text.splitlines()[0].split()[:5] == ["Test", "case", "Completed", "Average", "Area"]
    assert "Case 1 switch_1" in text and "paired over 3 seeds" in text


def test_command_line_refuses_bad_arguments(capsys):
    assert ex.main(["--trials", "0"]) == 2
    assert ex.main(["--legs", "9", "9", "9"]) == 2
    assert "does not fit" in capsys.readouterr().err
    for bad in ("-1", "nan"):
        assert ex.main(["--handover-brake", bad]) == 2
        assert "--handover-brake must be >= 0" in capsys.readouterr().err
        assert ex.main(["--handover-torque", bad]) == 2
        assert "--handover-torque must be >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ex.main(["--switch", "maybe"])


def test_min_centre_distance_is_the_closest_approach_in_3d():
    # two samples, three blimps: the closest pair is 2-3 in the second sample, 0.5 m apart in
    # height and 1.2 m along the ground -> 1.3 m
    pos = np.array([[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]],
                    [[0.0, 0.0], [3.0, 0.0], [3.0, 1.2]]])
    h = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.5]])
    assert ex.min_centre_distance_m(h, pos) == pytest.approx(1.3)


def test_the_handover_brake_reaches_the_ground_stations_config():
    # --handover-brake K: the swarm's [formation] handover_brake_per_m_s, off (0) by default
    assert ex._config(ex.Variant()).formation.handover_brake_per_m_s == 0.0
    v = ex.variant_from(ex.build_parser().parse_args(["--handover-brake", "2"]))
    assert ex._config(v).formation.handover_brake_per_m_s == 2.0
    assert "handover brake 2" in v.label()


def test_the_handover_torque_reaches_the_ground_stations_config():
    # --handover-torque T: the swarm's [formation] handover_torque_nm; 0 (the default) keeps
    # the swarm file's, the operator stick's 0.012 N.m
    assert ex._config(ex.Variant()).formation.handover_torque_nm == 0.018
    assert "torque" not in ex.Variant().label()
    v = ex.variant_from(ex.build_parser().parse_args(["--handover-torque", "0.018"]))
    assert ex._config(v).formation.handover_torque_nm == 0.018
    assert "handover torque 0.018 N.m" in v.label()


def test_the_tree_summary_averages_the_trials_that_flew_a_tree():
    flat = {"tree_depth_max": 1, "slot_error_rms_by_depth_m": {"1": 0.5},
            "occluded_share": {"2": 0.0, "3": 0.0}}
    tree_a = {"tree_depth_max": 2, "slot_error_rms_by_depth_m": {"1": 3.0, "2": 1.0},
              "occluded_share": {"2": 0.1, "3": 0.3}}
    tree_b = {"tree_depth_max": 3, "slot_error_rms_by_depth_m": {"1": 2.0, "2": math.nan,
                                                                 "3": 1.5},
              "occluded_share": {"2": 0.2, "3": 0.2}}
    assert ex.tree_summary([flat, {}]) is None        # three blimps, or an older trial's JSON
    got = ex.tree_summary([flat, tree_a, tree_b])
    assert got["trials"] == 2 and got["depth_max"] == 3
    assert got["slot_error_rms_by_depth_m"] == {"1": 2.5, "2": 1.0, "3": 1.5}   # NaN left out
    assert got["occluded_share"] == pytest.approx(0.2)
