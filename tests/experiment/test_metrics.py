"""Every metric of sitl/metrics.py against values computed by hand on a small recorded trajectory
(data/small_trial.csv, in the per-trial CSV format the experiment writes): three blimps at 1 Hz,
the leader flying north 1 m/s, two followers 2 m behind it at +-w east, so the triangle's area is
2 w. The hand computation is written beside each assertion."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl import metrics
from sitl.experiment import read_samples_csv

DATA = Path(__file__).parent / "data" / "small_trial.csv"
WAYPOINTS = [(5.0, 0.0), (7.0, 0.0), (9.0, 0.0)]   # j, j+1, goal


@pytest.fixture
def traj() -> metrics.Trajectory:
    return read_samples_csv(DATA)


def test_csv_reads_back_the_recorded_columns(traj):
    assert traj.order == (1, 2, 3)
    assert traj.t_s.tolist() == [float(t) for t in range(10)]
    assert traj.pos_m.shape == (10, 3, 2)
    assert traj.valid[:, 1].tolist() == [True] * 3 + [False] * 2 + [True] * 5   # blimp 2 at t=3,4
    assert traj.valid[:, 2].tolist() == [True] * 6 + [False] + [True] * 3       # blimp 3 at t=6


def test_triangle_area_is_half_the_cross_product():
    # (0,0), (2,0), (0,3): a right triangle with legs 2 and 3 -> 3 m^2, either orientation
    a, b, c = np.array([0.0, 0.0]), np.array([2.0, 0.0]), np.array([0.0, 3.0])
    assert metrics.triangle_area(a, b, c) == pytest.approx(3.0)
    assert metrics.triangle_area(a, c, b) == pytest.approx(3.0)


def test_formation_area_follows_the_width(traj):
    # area = 0.5 * base (2 w) * height (2 m) = 2 w: w = 0.5 except t=5 (1.0) and t=6 (0.75)
    expected = [1.0] * 5 + [2.0, 1.5] + [1.0] * 3
    assert metrics.formation_area(traj.pos_m) == pytest.approx(expected)


def test_formation_area_of_more_blimps_averages_consecutive_triangles():
    # 4 blimps: triangles (1,2,3) of area 1 and (2,3,4) of area 3 -> mean 2
    pos = np.array([[[0, 0], [2, 0], [0, 1], [2, 3]]], dtype=float)
    assert metrics.triangle_area(pos[0, 1], pos[0, 2], pos[0, 3]) == pytest.approx(3.0)
    assert metrics.formation_area(pos) == pytest.approx([2.0])
    assert math.isnan(metrics.formation_area(pos[:, :2])[0])   # two blimps: no triangle


def test_waypoint_times_are_first_arrivals_in_order(traj):
    # leader at (t, 0): within 0.6 m of (5,0) first at t=5, of (7,0) at 7, of (9,0) at 9
    assert metrics.waypoint_times(traj.t_s, traj.pos_m, traj.leader, traj.order,
                                  WAYPOINTS) == [5.0, 7.0, 9.0]
    # a waypoint never reached: it and every later one are NaN
    far = metrics.waypoint_times(traj.t_s, traj.pos_m, traj.leader, traj.order,
                                 [(5.0, 0.0), (5.0, 3.0), (9.0, 0.0)])
    assert far[0] == 5.0 and math.isnan(far[1]) and math.isnan(far[2])


def test_every_metric_matches_the_hand_computation(traj):
    m = metrics.evaluate(traj, WAYPOINTS, d_setpoint_m=1.5, before_s=3.0)
    # window: t >= t_j - 3 = 2 -> 8 samples, areas [1, 1, 1, 2, 1.5, 1, 1, 1]
    # reference: mean area at t = 2, 3, 4 (before waypoint j) = 1.0
    assert m.reference_area_m2 == pytest.approx(1.0)
    assert m.average_area_m2 == pytest.approx(9.5 / 8)                 # 1.1875
    # errors vs 1.0: [0, 0, 0, 1, 0.5, 0, 0, 0] -> sqrt(1.25 / 8)
    assert m.area_rmse_m2 == pytest.approx(math.sqrt(1.25 / 8))        # 0.3953
    # vs the window mean 1.1875: six of -0.1875, one 0.8125, one 0.3125
    assert m.area_std_m2 == pytest.approx(
        math.sqrt((6 * 0.1875**2 + 0.8125**2 + 0.3125**2) / 8))       # 0.3480
    # true distances: blimp 2 at 2.0 (error 0.5), blimp 3 at 1.5 (error 0), 8 samples each
    assert m.distance_error_rms_m == pytest.approx(math.sqrt(8 * 0.25 / 16))
    assert m.distance_error_mean_m == pytest.approx(0.25)
    # blind: blimp 2 at t=3,4 (2 s) + blimp 3 at t=6 (1 s); longest gap 3 -> 5 = 2 s
    assert m.blind_s == pytest.approx(3.0)
    assert m.longest_gap_s == pytest.approx(2.0)
    assert m.longest_reacquire_s == 0.0 and m.switches == 0
    assert m.acquired_s == 0.0
    assert list(m.waypoint_s) == [5.0, 7.0, 9.0]
    # end: followers at (7, +-0.5), goal (9, 0): sqrt(4 + 0.25)
    assert m.end_goal_distance_m == pytest.approx(math.sqrt(4.25))
    assert m.completed and m.why_not == ""


def test_a_dropout_longer_than_the_tolerance_breaks_completion(traj):
    # the same 2 s gap of blimp 2 against a 1.5 s tolerance
    m = metrics.evaluate(traj, WAYPOINTS, 1.5, dropout_tolerance_s=1.5, before_s=3.0)
    assert not m.completed
    assert m.why_not.startswith("blimp 2 lost its leader for 2.0 s at 3.0 s")


def test_a_blimp_far_from_the_goal_breaks_completion(traj):
    m = metrics.evaluate(traj, WAYPOINTS, 1.5, goal_radius_m=2.0, before_s=3.0)
    assert not m.completed and "from the goal" in m.why_not


def test_without_a_tree_criterion_5_is_the_goal_distance(traj):
    m = metrics.evaluate(traj, WAYPOINTS, 1.5, before_s=3.0)
    assert m.end_formation_m == m.end_goal_distance_m == pytest.approx(math.sqrt(4.25))


def test_end_reach_of_a_tree_is_the_distance_from_whom_it_follows():
    # goal (9, 0); leader 1 at (9, 0); blimp 2 follows 1 at (7, 0): 2 m from the goal;
    # blimp 3 follows 2 at (5, 0): 4 m from the goal, 2 m from blimp 2 -> 2;
    # blimp 4 follows 3 at (5, 4): 5.66 m from the goal, 4 m from blimp 3 -> 4
    pos = np.array([[9, 0], [7, 0], [5, 0], [5, 4]], dtype=float)
    follows = np.array([0, 1, 2, 3])
    reach = metrics.end_reach_m(pos, follows, (1, 2, 3, 4), (9.0, 0.0))
    assert reach == pytest.approx([0.0, 2.0, 2.0, 4.0])
    # a follower of the leader is held to the goal, however near the leader it is
    reach = metrics.end_reach_m(np.array([[9, 0], [5, 0]], float), np.array([0, 1]), (1, 2),
                                (9.0, 0.0))
    assert reach == pytest.approx([0.0, 4.0])


def test_a_chain_end_far_from_whom_it_follows_breaks_completion(traj):
    # the last sample: blimp 3 follows blimp 2 (a tree). Followers at (7, +-0.5): 1 m apart,
    # sqrt(4.25) = 2.06 m from the goal. With a 2.0 m bound blimp 2 fails on the goal and
    # blimp 3 passes by its parent; move blimp 3 to 2.5 m from blimp 2: both reasons named
    follows = traj.follows.copy()
    follows[-1] = [0, 1, 2]
    tree = replace(traj, follows=follows)
    m = metrics.evaluate(tree, WAYPOINTS, 1.5, goal_radius_m=2.1, before_s=3.0)
    assert m.completed and m.end_formation_m == pytest.approx(math.sqrt(4.25))
    pos = tree.pos_m.copy()
    pos[-1, 2] = pos[-1, 1] + [-2.5, 0.0]
    far = metrics.evaluate(replace(tree, pos_m=pos), WAYPOINTS, 1.5, goal_radius_m=2.1,
                           before_s=3.0)
    assert far.end_formation_m == pytest.approx(2.5) and not far.completed
    assert far.why_not.startswith("blimp 3 ended")
    assert "from blimp 2, whom it follows" in far.why_not


def _switched(traj: metrics.Trajectory) -> metrics.Trajectory:
    """From t=5 blimp 3 leads; blimps 1 and 2 follow it; blimp 2 has no track of it at
    t=5..8 (a re-acquisition of 4 s, ending at t=9); its earlier gap is removed."""
    leader = traj.leader.copy()
    follows = traj.follows.copy()
    valid = traj.valid.copy()
    leader[5:] = 3
    follows[5:] = [3, 3, 0]
    valid[3:5, 1] = True
    valid[5:9, 1] = False
    return replace(traj, leader=leader, follows=follows, valid=valid)


def test_a_search_after_a_leader_change_is_a_reacquisition(traj):
    sw = _switched(traj)
    assert metrics.leader_changes(sw.t_s, sw.leader) == [(5.0, 1, 3)]
    gaps = metrics.sight_gaps(sw)
    # blimp 3 leads from t=5: its missing track at t=6 is no gap
    assert gaps == [metrics.Gap(2, 5.0, 9.0, True)]
    m = metrics.evaluate(sw, WAYPOINTS, 1.5, before_s=3.0)
    assert m.switches == 1 and m.longest_reacquire_s == pytest.approx(4.0)
    assert m.longest_gap_s == 0.0 and m.blind_s == pytest.approx(4.0)
    # blimp 3 leads from t=5 at (t-2, 0.5 except 1.0 and 0.75 at t=5, 6): 0.5 m from (5, 0) at
    # t=7 and from (7, 0) at t=9, never near (9, 0)
    assert m.waypoint_s[:2] == (7.0, 9.0) and math.isnan(m.waypoint_s[2])
    assert not m.completed and m.why_not == "the leader did not reach the goal"
    m3 = metrics.evaluate(sw, WAYPOINTS, 1.5, reacquire_s=3.0, before_s=3.0)
    assert m3.why_not.startswith("blimp 2 took 4.0 s to find its new leader")


def test_a_formation_that_never_forms_is_not_completed(traj):
    never = replace(traj, valid=np.zeros_like(traj.valid))
    m = metrics.evaluate(never, WAYPOINTS, 1.5)
    assert math.isnan(m.acquired_s) and not m.completed
    assert m.why_not.startswith("the formation did not hold every track")


@pytest.mark.parametrize("k, n, lo, hi", [
    (3, 3, 0.4385, 1.0),        # the paper's 3/3
    (1, 3, 0.0615, 0.7923),     # the paper's 1/3
    (0, 10, 0.0, 0.2775),
    (10, 20, 0.2993, 0.7007),
])
def test_wilson_interval_matches_tabulated_values(k, n, lo, hi):
    a, b = metrics.wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)


def test_mean_interval_uses_student_t():
    # mean 2, sd 1, n 3: half width t(0.975, 2) / sqrt(3) = 4.303 / 1.732
    m, lo, hi = metrics.mean_interval([1.0, 2.0, 3.0, math.nan])
    assert m == 2.0 and hi - m == pytest.approx(4.303 / math.sqrt(3))
    assert metrics.mean_interval([5.0]) == (5.0, 5.0, 5.0)
    assert all(math.isnan(x) for x in metrics.mean_interval([]))


def test_layout_score_by_hand():
    # three samples, blimps 1 (leads) and 2, 3 (follow); blimp 3 becomes observable at 0.2 s
    t = np.array([0.0, 0.1, 0.2])
    non_leader = np.array([[False, True, True]] * 3)
    observable = np.array([[False, True, False], [False, True, False], [False, True, True]])
    near = np.array([[False, True, False], [False, False, False], [False, True, True]])
    pos = np.array([[np.nan, 0.3, 2.0], [np.nan, 5.0, 2.0], [np.nan, 0.4, 0.0]])
    head = np.radians(np.array([[np.nan, 3.0, 40.0], [np.nan, 4.0, 40.0], [np.nan, 0.0, 0.0]]))
    mode = np.array([["", "fallback", "fallback"], ["", "slot", "fallback"],
                     ["", "slot", ""]], dtype=object)
    s = metrics.layout_score(t, non_leader, observable, near, pos, head, mode)
    assert s.observable_share == pytest.approx(4 / 6)
    # observable and near: 0.3 (t 0), 0.4 and 0.0 (t 0.2); 5.0 at t 0.1 is not near anyone
    assert s.position_rms_m == pytest.approx(math.sqrt((0.09 + 0.16 + 0.0) / 3))
    assert s.heading_rms_deg == pytest.approx(math.sqrt((9 + 16 + 0 + 0) / 4))
    assert s.observable_s == pytest.approx(0.2)
    assert s.fallback_share == pytest.approx(3 / 5)
    # from 0.1 s on; and a blimp never observable leaves the time to observability NaN
    late = metrics.layout_score(t, non_leader, observable, near, pos, head, mode, after_s=0.1)
    assert late.observable_share == pytest.approx(3 / 4)
    never = metrics.layout_score(t, non_leader, observable & np.array([True, True, False]),
                                 near, pos, head, mode)
    assert math.isnan(never.observable_s)


def test_tree_depth_counts_the_links_to_the_leader():
    order = (1, 2, 3, 4, 5)
    follows = np.array([[0, 1, 1, 2, 4],        # 2, 3 -> 1; 4 -> 2; 5 -> 4
                        [0, 1, 4, 3, 1],        # 3 -> 4 -> 3: a cycle
                        [0, 1, 9, 1, 1]])       # 3 follows a blimp outside the swarm
    assert metrics.tree_depth(follows, order).tolist() == [[0, 1, 1, 2, 3],
                                                            [0, 1, -1, -1, 1],
                                                            [0, 1, -1, 1, 1]]


def test_slot_error_is_the_distance_from_the_slot_at_the_true_pose():
    # leader 1 at the origin facing east (yaw pi/2: north, east coordinates); blimp 2 flies the
    # slot (r 1.5, b 0.25) of a camera 0.41 m ahead: centre (a + r cos b) behind the leader and
    # r sin b to its left (the leader seen to the right), i.e. west and north of it
    a, r, b = 0.41, 1.5, 0.25
    slot = (-(a + r * math.cos(b)), r * math.sin(b))          # (north, east) for yaw pi/2
    pos = np.array([[[0.0, 0.0], [r * math.sin(b), -(a + r * math.cos(b))], [0.3, -1.0]]])
    assert slot == pytest.approx((pos[0, 1, 1], pos[0, 1, 0]))
    yaw = np.full((1, 3), math.pi / 2)
    follows = np.array([[0, 1, 2]])
    rng = np.array([[math.nan, r, math.nan]])
    brg = np.array([[math.nan, b, math.nan]])
    err = metrics.slot_error_m(pos, yaw, follows, (1, 2, 3), rng, brg, a)
    assert err[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(err[0, 0]) and math.isnan(err[0, 2])      # leader; no slot given
    moved = pos.copy()
    moved[0, 1] += (0.3, 0.4)
    assert metrics.slot_error_m(moved, yaw, follows, (1, 2, 3), rng, brg, a)[0, 1] \
        == pytest.approx(0.5)


def test_sight_blocked_by_a_third_hull_seen_from_above():
    order = (1, 2, 3)
    follows = np.array([[0, 1, 1]])
    yaw = np.zeros((1, 3))                                     # all face north
    # 3 sits 3 m behind the leader; 2 right between them: its hull crosses 3's sight line
    between = np.array([[[0.0, 0.0], [-1.5, 0.0], [-3.0, 0.0]]])
    assert metrics.sight_blocked(between, yaw, follows, order).tolist() == [[False, False, True]]
    # 2 beside the line by more than its half diameter (0.2 m): clear; turned broadside
    # (its half length, 0.4 m, across the line) the same offset of 0.3 m blocks
    beside = between.copy()
    beside[0, 1, 1] = 0.3
    assert not metrics.sight_blocked(beside, yaw, follows, order)[0, 2]
    broadside = yaw.copy()
    broadside[0, 1] = math.pi / 2
    assert metrics.sight_blocked(beside, broadside, follows, order)[0, 2]
    # a blimp beyond whom it follows, or behind the camera, never blocks
    beyond = np.array([[[0.0, 0.0], [1.5, 0.0], [-3.0, 0.0]]])
    assert not metrics.sight_blocked(beyond, yaw, follows, order).any()
