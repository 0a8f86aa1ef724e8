"""The swarm layout (groundstation/layout.py) on exact, hand-made sightings: which blimps are
observable from which sightings (nobody, one observer, a mutual pair, a chain), latency (a
sighting applied at its capture time), an outlier gated, and a blimp unseen for seconds. The
detections are made by inverting paper eqs 2-3 for known poses, so the estimator's inputs are
what the detector would give; no simulator.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from groundstation.config import Calibration
from groundstation.layout import SwarmLayout, wrap
from groundstation.vision import Detection

CAL = Calibration(228.5, (160.0, 120.0), (320, 240))
AHEAD = 0.4     # camera ahead of the centre [m]
L0 = 0.4        # the band's real size behind l_f [m]


def detection(obs: tuple[float, float, float], tgt: tuple[float, float, float], sysid: int,
              clipped: bool = False, scale: float = 1.0) -> Detection | None:
    """What obs's camera sees of tgt (poses (north, east, heading) in any common frame), as a
    band detection that eqs 2-3 invert exactly; None when outside the 70 deg field of view.
    `scale` multiplies the range (an outlier)."""
    n, e, h = obs
    cn, ce = n + AHEAD * math.cos(h), e + AHEAD * math.sin(h)
    dn, de = tgt[0] - cn, tgt[1] - ce
    z = (dn * math.cos(h) + de * math.sin(h)) * scale      # forward
    x = (-dn * math.sin(h) + de * math.cos(h)) * scale     # right
    if z <= 0.1 or abs(math.atan2(x, z)) > math.radians(35):
        return None
    lf = CAL.focal_px * L0 / z
    i = CAL.principal_point_px[0] + CAL.focal_px * x / z
    return Detection(sysid, (i, 120.0), lf, L0, lf * lf, clipped, "band",
                     (int(i - lf), 100, int(2 * lf), int(lf)))


def layout(order=(1, 2, 3)) -> SwarmLayout:
    return SwarmLayout(order, order[0], {s: CAL for s in order}, {s: AHEAD for s in order})


def feed(lay: SwarmLayout, poses: dict, gyro_offset: dict, sees: list[tuple[int, int]],
         t0: float, t1: float, rate_hz: float = 30.0, heading_rate: dict | None = None,
         velocity: dict | None = None):
    """Fly `poses` (true north, east, heading at t0; constant velocity and turn rate) from t0
    to t1: BLIMP_STATE yaw = true heading - gyro_offset at 20 Hz, and the sightings `sees`
    (observer, target) at rate_hz, each at its capture time. Returns the poses at t1."""
    heading_rate = heading_rate or {}
    velocity = velocity or {}

    def pose(s, t):
        n, e, h = poses[s]
        vn, ve = velocity.get(s, (0.0, 0.0))
        return (n + vn * (t - t0), e + ve * (t - t0), h + heading_rate.get(s, 0.0) * (t - t0))

    steps = int(round((t1 - t0) * 60))
    for k in range(steps + 1):
        t = t0 + k / 60.0
        if k % 3 == 0:
            for s in poses:
                n, e, h = pose(s, t)
                lay.on_telemetry(s, t, wrap(h - gyro_offset[s]), heading_rate.get(s, 0.0), 1.2)
        if k % int(60 / rate_hz) == 0:
            for o in {o for o, _ in sees}:
                dets = [d for o2, tg in sees if o2 == o
                        if (d := detection(pose(o, t), pose(tg, t), tg)) is not None]
                lay.on_detections(o, t, dets)
    return {s: pose(s, t1) for s in poses}


def in_leader_frame(poses: dict, s: int, leader: int = 1) -> tuple[float, float, float]:
    """The truth the layout should give: blimp s ahead of / right of the leader, its heading
    relative to the leader's."""
    n, e, h = poses[leader]
    dn, de = poses[s][0] - n, poses[s][1] - e
    return (dn * math.cos(h) + de * math.sin(h), -dn * math.sin(h) + de * math.cos(h),
            wrap(poses[s][2] - h))


def _chain() -> dict:
    """Leader 1 at the origin looking back at 2; 2 faces the leader and sees 3 20 deg to its
    left, 1.5 m away; 3 faces 2. The leader cannot see 3, nor 3 the leader."""
    p2 = (-1.3, -0.9)
    h2 = math.atan2(-p2[1], -p2[0])
    p3 = (p2[0] + 1.5 * math.cos(h2 - 0.35), p2[1] + 1.5 * math.sin(h2 - 0.35))
    return {1: (0.0, 0.0, math.atan2(p2[1], p2[0])), 2: (*p2, h2),
            3: (*p3, math.atan2(p2[1] - p3[1], p2[0] - p3[0]))}


CHAIN = _chain()
# Each gyro starts from its own unknown zero (the offset: the true heading at boot).
OFFSETS = {1: 0.7, 2: -1.9, 3: 2.6}


@pytest.mark.parametrize("sees, placed, observable", [
    # nobody sees anybody: only the leader (the frame's origin) is known
    ([], {2: False, 3: False}, {2: False, 3: False}),
    # the leader sees 2: its position is known, its heading is not (nothing constrains it)
    ([(1, 2)], {2: True, 3: False}, {2: False, 3: False}),
    # 2 sees the leader only: 2 is somewhere on a circle round it: not placed at all
    ([(2, 1)], {2: False, 3: False}, {2: False, 3: False}),
    # mutual: the leader and 2 see each other: 2's position and heading are known
    ([(1, 2), (2, 1)], {2: True, 3: False}, {2: True, 3: False}),
    # a chain leader <-> 2 <-> 3: 3 is known through 2 though the leader never sees it
    ([(1, 2), (2, 1), (2, 3), (3, 2)], {2: True, 3: True}, {2: True, 3: True}),
    # 2 known (mutual) and 2 sees 3: 3's position is known, its heading is not
    ([(1, 2), (2, 1), (2, 3)], {2: True, 3: True}, {2: True, 3: False}),
])
def test_observability_follows_the_sightings(sees, placed, observable):
    lay = layout()
    end = feed(lay, CHAIN, OFFSETS, sees, 0.0, 2.0)
    est = lay.estimate(2.0)
    assert est.leader == 1 and est[1].observable and est[1].x_m == 0.0
    for s in (2, 3):
        assert est[s].placed == placed[s], s
        assert est[s].observable == observable[s], s
        want = in_leader_frame(end, s)
        if observable[s]:
            assert est[s].x_m == pytest.approx(want[0], abs=0.02)
            assert est[s].y_m == pytest.approx(want[1], abs=0.02)
            assert wrap(est[s].heading_rad - want[2]) == pytest.approx(0.0, abs=0.01)


def test_mutual_observation_gives_the_relative_heading_exactly():
    # one simultaneous pair of sightings fixes the relative heading: no motion needed
    poses = {1: (0.0, 0.0, 2.0),
             2: (1.6 * math.cos(2.2), 1.6 * math.sin(2.2), 2.2 + math.pi - 0.3)}
    lay = layout((1, 2))
    lay.on_telemetry(1, 0.0, 0.1, 0.0, 1.2)     # gyro yaws with arbitrary zeros
    lay.on_telemetry(2, 0.0, -2.5, 0.0, 1.0)
    lay.on_detections(1, 0.0, [detection(poses[1], poses[2], 2)])
    lay.on_detections(2, 0.0, [detection(poses[2], poses[1], 1)])
    est = lay.estimate(0.0)
    want = in_leader_frame(poses, 2)
    assert wrap(est[2].heading_rad - want[2]) == pytest.approx(0.0, abs=1e-9)
    assert est[2].heading_sigma_rad < 0.05
    assert lay.counts["mutual"] == 1


def test_latency_a_late_frame_is_applied_at_its_capture_time():
    # blimp 2 moves at 0.5 m/s; camera 1's frame of t = 1.0 s arrives after camera 2's of
    # t = 1.05 s: replayed in time order it gives exactly what in-order delivery gives
    poses = {1: (0.0, 0.0, math.pi), 2: (-1.5, 0.0, 0.0)}
    offsets = {1: 0.3, 2: -0.4}
    vel = {2: (0.5, 0.0)}
    sees = [(1, 2), (2, 1)]

    def run(late: bool) -> SwarmLayout:
        lay = layout((1, 2))
        feed(lay, poses, offsets, sees, 0.0, 0.95, velocity=vel)
        for s in (1, 2):
            lay.on_telemetry(s, 1.05, wrap(poses[s][2] - offsets[s]), 0.0, 1.2)

        def at(t, s):
            return (poses[s][0] + vel.get(s, (0, 0))[0] * t, poses[s][1], poses[s][2])

        first = (1, 1.0, [detection(at(1.0, 1), at(1.0, 2), 2)])
        second = (2, 1.05, [detection(at(1.05, 2), at(1.05, 1), 1)])
        for obs, t, dets in ([second, first] if late else [first, second]):
            lay.on_detections(obs, t, dets)
        return lay

    in_order, late = run(False), run(True)
    assert late.counts["replayed"] == 1 and late.counts["late"] == 0
    a, b = in_order.estimate(1.2), late.estimate(1.2)
    assert b[2].x_m == pytest.approx(a[2].x_m, abs=1e-9)
    assert b[2].y_m == pytest.approx(a[2].y_m, abs=1e-9)
    # and predicted to the query time: 2 moved on toward the leader, who faces it
    assert b[2].x_m == pytest.approx(1.5 - 0.5 * 1.2, abs=0.05)


def test_a_sighting_older_than_the_replay_window_is_dropped():
    # 1 s behind the newest measurement: too late to be fused, counted
    lay = layout((1, 2))
    poses = {1: (0.0, 0.0, math.pi), 2: (-1.5, 0.0, 0.0)}
    feed(lay, poses, {1: 0.0, 2: 0.0}, [(1, 2)], 0.0, 2.0)
    lay.on_detections(1, 0.5, [detection(poses[1], poses[2], 2)])
    assert lay.counts["late"] == 1


def test_an_outlier_is_gated():
    # a mutual pair tracked for 2 s, then one sighting at twice the range: refused, unchanged
    poses = {1: (0.0, 0.0, math.pi), 2: (-1.5, 0.2, 0.1)}
    lay = layout((1, 2))
    feed(lay, poses, {1: 0.5, 2: -0.5}, [(1, 2), (2, 1)], 0.0, 2.0)
    before = lay.estimate(2.0)[2]
    gated = lay.counts["gated"]
    lay.on_detections(1, 2.01, [detection(poses[1], poses[2], 2, scale=2.0)])
    after = lay.estimate(2.01)[2]
    assert lay.counts["gated"] == gated + 1
    assert after.x_m == pytest.approx(before.x_m, abs=0.01)
    assert after.y_m == pytest.approx(before.y_m, abs=0.01)


def test_unseen_for_seconds_then_seen_again():
    # seen (mutual), then out of every camera for 6 s: its position sigma grows past the
    # observable bound; seen again, it is observable at once, at the right place
    poses = {1: (0.0, 0.0, math.pi), 2: (-1.5, 0.0, 0.0)}
    offsets = {1: 0.2, 2: 1.1}
    lay = layout((1, 2))
    feed(lay, poses, offsets, [(1, 2), (2, 1)], 0.0, 2.0)
    assert lay.estimate(2.0)[2].observable
    feed(lay, poses, offsets, [], 2.0, 8.0)
    gone = lay.estimate(8.0)[2]
    assert not gone.observable and gone.placed
    assert gone.position_sigma_m > 0.3
    feed(lay, poses, offsets, [(1, 2), (2, 1)], 8.0, 8.5)
    back = lay.estimate(8.5)[2]
    assert back.observable
    assert back.x_m == pytest.approx(1.5, abs=0.03) and back.y_m == pytest.approx(0, abs=0.03)


def test_a_leader_switch_re_expresses_the_layout():
    # the same swarm seen from the new leader's frame: 1 and 3 where they truly are from 2
    lay = layout()
    end = feed(lay, CHAIN, OFFSETS, [(1, 2), (2, 1), (2, 3), (3, 2)], 0.0, 2.0)
    est = lay.estimate(2.0, leader=2)
    assert est.leader == 2 and est[2].x_m == 0.0
    for s in (1, 3):
        want = in_leader_frame(end, s, leader=2)
        assert est[s].x_m == pytest.approx(want[0], abs=0.02)
        assert est[s].y_m == pytest.approx(want[1], abs=0.02)
        assert wrap(est[s].heading_rad - want[2]) == pytest.approx(0.0, abs=0.01)
        assert est[s].observable


def test_gyro_drift_is_followed_by_repeated_mutual_sightings():
    # blimp 2's gyro drifts 0.01 rad/s (0.4 rad in 40 s): the mutual sightings keep its
    # heading right to within a degree
    poses = {1: (0.0, 0.0, math.pi), 2: (-1.5, 0.0, 0.0)}
    lay = layout((1, 2))
    for k in range(40):
        offsets = {1: 0.0, 2: 0.01 * k}
        feed(lay, poses, offsets, [(1, 2), (2, 1)], float(k), k + 1.0)
    est = lay.estimate(40.0)[2]
    assert wrap(est.heading_rad - math.pi) == pytest.approx(0.0, abs=math.radians(1))


@pytest.mark.xfail(strict=True, reason=(
    "a clipped band's bearing (a tinted silhouette is measured by its uncut edge: "
    "test_a_silhouette_cut_by_the_border_is_measured_by_its_uncut_edge) is applied with the "
    "outline's 0.025 rad sigma: a slowly growing inward "
    "bias passes every gate and drags the blimp 0.55 m (SITL: 1.9 m, flagged observable). "
    "Giving it the target's half length as sigma fixes this and the layout flight (0.458 -> "
    "0.103 m) but flew the formation worse (seeds 21-60 without switching: 32/40 completed, "
    "contacts median 1, against 36/40 and 0), so it is not on main"))
def test_a_clipped_bearing_keeps_a_known_layout_but_cannot_pin_it():
    # 2 faces the leader 0.9 m away; both see each other for 2 s: 2 is known. Then only 2's
    # camera sees the leader, cut by the frame edge: the visible part's centroid lies inward
    # of the centre by a bias that grows as the leader leaves the view, here 0 -> 0.4 rad in
    # 3 s (measured in SITL: +0.366 rad read throughout while the truth went +0.35 -> +0.77).
    # Those bearings must not drag 2 round the leader: each has at least the leader's half
    # length as sigma at the predicted range (with the outline's 0.025 rad alone: 0.55 m
    # dragged).
    poses = {1: (0.0, 0.0, math.pi), 2: (-0.9 - 2 * AHEAD, 0.0, 0.0)}
    lay = layout((1, 2))
    offsets = {1: 0.4, 2: -1.1}
    feed(lay, poses, offsets, [(1, 2), (2, 1)], 0.0, 2.0)
    want = in_leader_frame(poses, 2)
    assert lay.estimate(2.0)[2].observable
    t = 2.0
    while t < 5.0:
        t += 1 / 30
        for s in poses:
            lay.on_telemetry(s, t, wrap(poses[s][2] - offsets[s]), 0.0, 1.2)
        d = detection(poses[2], poses[1], 1)
        shift = CAL.focal_px * math.tan(0.4 * (t - 2.0) / 3.0)
        lay.on_detections(2, t, [replace(d, centre_px=(d.centre_px[0] + shift, d.centre_px[1]),
                                         clipped=True)])
    after = lay.estimate(t)[2]
    assert math.hypot(after.x_m - want[0], after.y_m - want[1]) < 0.2


def _cut_silhouette(obs: tuple[float, float, float], tgt: tuple[float, float, float],
                    sysid: int, method: str) -> Detection:
    """What obs's camera sees of tgt, a tinted envelope (0.8 m x 0.4 m) facing it end-on near
    the right edge of the frame: the right border cuts the outline, whose left edge is exact
    (its bearing atan(0.2 / d) left of the centre's, d the camera-to-centre range); the box
    runs from that edge to the border, and its centre is the visible part's, inward of the
    target's centre."""
    n, e, h = obs
    cn, ce = n + AHEAD * math.cos(h), e + AHEAD * math.sin(h)
    dn, de = tgt[0] - cn, tgt[1] - ce
    d = math.hypot(dn, de)
    psi = wrap(math.atan2(de, dn) - h)
    x_left = CAL.principal_point_px[0] + CAL.focal_px * math.tan(psi - math.atan(0.2 / d))
    lf = CAL.focal_px * 0.4 / d
    box = (int(round(x_left)), 100, 320 - int(round(x_left)), int(lf))
    return Detection(sysid, (box[0] + box[2] / 2.0, 120.0), lf, 0.4, lf * box[2], True, method,
                     box, 0.8 if method == "silhouette" else 0.0)


@pytest.mark.parametrize("method, within_m, beyond_m", [
    ("silhouette", 0.0, 0.02),     # the uncut edge: the layout stays where it was
    ("band", 0.05, math.inf)])     # the cut box's centre (no edge model): dragged by its bias
def test_a_silhouette_cut_by_the_border_is_measured_by_its_uncut_edge(method, within_m,
                                                                       beyond_m):
    """2 and the leader see each other for 2 s (2 is known); then, for 3 s, only 2 sees the
    leader, 0.9 m away near the right edge of its view, the outline cut by the border. The
    centre of the part inside the frame is 0.05 rad inward of the leader's centre (2.3 sigma of
    a bearing), and the layout would turn 2 round the leader by it; a tinted silhouette's left
    edge is exact, and measured as that edge (layout.clipped_sighting) it holds 2 within 2 cm.
    The band's box (centroid bearing, as before) is the control: it moves 2 by over 5 cm."""
    h2 = 0.0
    psi = 0.5                                   # the leader's bearing in 2's camera
    cam = (AHEAD, 0.0)
    lead = (cam[0] + 0.9 * math.cos(psi), cam[1] + 0.9 * math.sin(psi))
    poses = {1: (*lead, math.atan2(cam[1] - lead[1], cam[0] - lead[0])), 2: (0.0, 0.0, h2)}
    lay = layout((1, 2))
    offsets = {1: 0.4, 2: -1.1}
    feed(lay, poses, offsets, [(1, 2), (2, 1)], 0.0, 2.0)
    want = in_leader_frame(poses, 2)
    before = lay.estimate(2.0)[2]
    assert before.observable
    assert math.hypot(before.x_m - want[0], before.y_m - want[1]) < 0.02
    t = 2.0
    while t < 5.0:
        t += 1 / 30
        for s in poses:
            lay.on_telemetry(s, t, wrap(poses[s][2] - offsets[s]), 0.0, 1.2)
        lay.on_detections(2, t, [_cut_silhouette(poses[2], poses[1], 1, method)])
    after = lay.estimate(t)[2]
    moved = math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)
    assert within_m <= moved < beyond_m, moved


@pytest.mark.parametrize("ref", [1, 3])
def test_the_transition_is_constant_velocity_relative_to_the_reference(ref):
    """_transition(dt) (built from a per-reference plan of cells): each blimp's position moves
    by (its velocity - the reference's) dt and its heading offset by its rate dt, while the
    reference's own position and offset stay zero; the process noise is filterpy's discrete
    white noise per axis, projected the same way. Checked cell by cell against that definition,
    after a switch of reference as well."""
    import numpy as np
    from filterpy.common import Q_discrete_white_noise

    from groundstation.layout import NB

    lay = layout((1, 2, 3, 4))
    lay.set_leader(ref)
    for dt in (0.001, 1 / 30, 0.05, 0.37):
        F, Q = lay._transition(dt)
        n = NB * 4
        want_f, q_abs, a = np.eye(n), np.zeros((n, n)), np.eye(n)
        r = NB * lay.index[ref]
        q = Q_discrete_white_noise(2, dt, lay.p.accel_sigma_m_s2 ** 2)
        qb = Q_discrete_white_noise(2, dt, lay.p.drift_walk_rad2_s3)
        qb[0, 0] += lay.p.offset_walk_rad2_s * dt
        for s in (1, 2, 3, 4):
            b = NB * lay.index[s]
            for axis in (0, 1):
                p, v = b + axis, b + 2 + axis
                q_abs[p, p], q_abs[p, v], q_abs[v, p], q_abs[v, v] = q.ravel()
                if s != ref:
                    want_f[p, v], want_f[p, r + 2 + axis], a[p, r + axis] = dt, -dt, -1.0
            if s != ref:
                want_f[b + 4, b + 5] = dt
                q_abs[b + 4:b + 6, b + 4:b + 6] = qb
        for k in (0, 1, 4, 5):
            a[r + k, :] = 0.0
        assert np.array_equal(F, want_f)
        assert np.array_equal(Q, a @ q_abs @ a.T)


def test_forward_speed_is_the_velocity_along_the_nose_once_the_others_see_it_move():
    # 1 and 2 face each other, still, and see each other (2's heading known); then the leader
    # turns north and flies along its nose at 0.5 m/s while 2 (facing east, still) watches it:
    # the others' sightings give its velocity, the along-the-nose cues the split between them
    lay = layout((1, 2))
    offsets = {1: 0.4, 2: -1.2}
    still = {1: (0.0, 0.0, -0.5 * math.pi), 2: (0.0, -1.5, 0.5 * math.pi)}
    feed(lay, still, offsets, [(1, 2), (2, 1)], 0.0, 2.0)
    # (nose to nose, their common speed along that one line is not observable: no sigma test)
    assert lay.forward_speed(1, 2.0)[0] == pytest.approx(0.0, abs=0.05)
    flying = {1: (0.0, 0.0, 0.0), 2: still[2]}
    feed(lay, flying, offsets, [(2, 1)], 2.0, 3.5, velocity={1: (0.5, 0.0)})
    v, sigma = lay.forward_speed(1, 3.5)
    assert v == pytest.approx(0.5, abs=0.1) and sigma < 0.15
    v2, _ = lay.forward_speed(2, 3.5)
    assert v2 == pytest.approx(0.0, abs=0.1)


def test_forward_speed_is_not_made_up():
    # nobody seen: the reference's speed is its prior (0 with a sigma the handover ignores);
    # a blimp never placed, or without a yaw, has none
    lay = layout((1, 2))
    lay.on_telemetry(1, 0.0, 0.3, 0.0, 1.2)
    v, sigma = lay.forward_speed(1, 0.5)
    assert v == 0.0 and sigma >= 0.25
    assert lay.forward_speed(2, 0.5) is None
    assert layout((1, 2)).forward_speed(1, 0.5) is None
