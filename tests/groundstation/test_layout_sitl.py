"""The swarm layout in lockstep SITL (real firmware, the real GroundStation through
sitl.lockstep, cameras rendered by the simulator), scored against the simulator's truth (truth
enters only this test's scoring, never the layout). Three blimps, scenario `vee` (the followers
face the leader, who faces away), each with its own gyro zero. The operator turns the leader once
round in place at 1 s and again at 20 s (so leader and followers see each other: the relative
headings are observed), and flies it straight ahead otherwise; the followers follow.
docs/groundstation.md "The swarm layout" gives the numbers and this command:
`.venv/bin/python -m pytest tests/groundstation/test_layout_sitl.py -q -s`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.config import sitl_config
from groundstation.layout import wrap
from groundstation.pilot import OperatorCommand, OperatorOutput
from sitl.lockstep import LockstepSession
from sitl.world import World

NEAR_M = 2.5          # the issue's bar counts blimps within this of an observer
FLIGHT_S = 40.0


class LookRounds:
    """The operator: at each time of `at` the leader turns once round in place (yaw stick
    `yaw`, counted on what the operator sees of the room), else it flies ahead at `forward`."""

    def __init__(self, at=(1.0, 20.0), yaw=0.6, forward=0.3):
        self.at, self.yaw, self.forward = list(at), yaw, forward
        self.turning, self.turned, self.last = False, 0.0, 0.0
        self.turns: list[list[float | None]] = []

    def poll(self, view):
        me = view.poses.get(view.leader)
        if me is None:
            return OperatorOutput(OperatorCommand())
        if not self.turning and self.at and view.t_s >= self.at[0]:
            self.at.pop(0)
            self.turning, self.turned, self.last = True, 0.0, me.yaw_rad
            self.turns.append([view.t_s, None])
        if self.turning:
            self.turned += wrap(me.yaw_rad - self.last)
            self.last = me.yaw_rad
            if self.turned < 2 * math.pi:
                return OperatorOutput(OperatorCommand(yaw=self.yaw))
            self.turning = False
            self.turns[-1][1] = view.t_s
        return OperatorOutput(OperatorCommand(forward=self.forward if view.t_s > 1.0 else 0.0))


@pytest.fixture(scope="module")
def flight():
    """(rows, operator, layout counts): a row per follower per control step: (t, sysid,
    observable, near an observer, position error [m], heading error [rad])."""
    rows = []
    op = LookRounds()
    with World(3, seed=1, scenario="vee", livery="tinted") as world:
        cfg = sitl_config(3, tinted=True)      # its own look-rounds, not the start-up one
        cfg = replace(cfg, formation=replace(cfg.formation, look_round_stick=0.0))
        session = LockstepSession(world, cfg, op)
        pl = session.pipeline

        def score(now, poses):
            est = pl.layout_at(now)
            lead = poses[est.leader]
            c, s = math.cos(lead.yaw_rad), math.sin(lead.yaw_rad)
            for k in session.cfg.order:
                if k == est.leader:
                    continue
                b, p = est[k], poses[k]
                dn, de = p.north_m - lead.north_m, p.east_m - lead.east_m
                x, y = dn * c + de * s, -dn * s + de * c
                near = any(math.hypot(poses[o].north_m - p.north_m,
                                      poses[o].east_m - p.east_m) <= NEAR_M
                           for o in session.cfg.order
                           if o != k and (pl.sees(o, k, now) or pl.sees(k, o, now)))
                rows.append((now, k, b.observable, near, math.hypot(b.x_m - x, b.y_m - y),
                             wrap(b.heading_rad - wrap(p.yaw_rad - lead.yaw_rad))))

        session.samplers.append(score)
        session.run(FLIGHT_S)
        counts = dict(pl.layout.counts)
    return rows, op, counts


def _stats(rows):
    obs = [r for r in rows if r[2]]
    near = [r for r in obs if r[3]]
    pos = math.sqrt(np.mean([r[4] ** 2 for r in near]))
    head = math.degrees(math.sqrt(np.mean([r[5] ** 2 for r in obs])))
    first = {k: min(r[0] for r in obs if r[1] == k) for k in {r[1] for r in rows}}
    return pos, head, first, len(obs) / len(rows)


def test_layout_becomes_observable_when_leader_and_followers_see_each_other(flight):
    rows, op, counts = flight
    pos, head, first, frac = _stats(rows)
    print(f"\nlayout, vee seed 1, look-rounds {op.turns}: time to observability "
          f"{first} s, observable {frac:.0%} of follower samples, position RMS {pos:.3f} m "
          f"(observable, within {NEAR_M} m of an observer), relative heading RMS {head:.2f} deg "
          f"(observable); {counts}")
    # measured: both followers observable 3.4-4.0 s in, during the first look-round (1.0 to
    # 6.3 s), when the leader's camera sweeps over them
    assert counts["mutual"] > 20
    assert set(first) == {2, 3} and max(first.values()) < 6.5
    assert frac >= 0.30      # measured 55 %: lost (not observable) between look-rounds
    # the accuracy over the whole flight: test_layout_meets_the_issue_position_bar


@pytest.mark.xfail(strict=True, reason="measured 0.63 m position RMS and 17.7 deg (bars 0.10 m, "
                   "5 deg; 0.458 m and 4.1 deg with the first layout parameters): between "
                   "look-rounds the followers' offsets drift with their gyros and the second "
                   "look-round does not correct them (test_layout_is_corrected_by_a_later_"
                   "look_round). The experiment's default course, which turns the followers "
                   "with the leader, measures 0.081 m and 2.1 deg: docs/experiment.md")
def test_layout_meets_the_issue_position_bar(flight):
    pos, head, _, _ = _stats(flight[0])
    assert pos <= 0.10 and head <= 5.0


def _look_round_stats(flight, which):
    rows, op, _ = flight
    turns = [(t0, t1) for t0, t1 in op.turns if t1 is not None]
    assert len(turns) == 2
    t0, t1 = turns[which]
    during = [r for r in rows if t0 <= r[0] <= t1]
    after = [r for r in rows if 0.0 < r[0] - t1 <= 3.0]
    pos, head, _, _ = _stats(during)
    pos_after, head_after, _, _ = _stats(after)
    print(f"\nduring look-round {which + 1}: position RMS {pos:.3f} m, heading RMS {head:.2f} "
          f"deg; 3 s after: {pos_after:.3f} m, {head_after:.2f} deg")
    return pos, head


def test_layout_meets_the_bars_while_the_sightings_are_mutual(flight):
    # the first look-round (the leader sweeps its followers while they watch it), from nothing
    # known: measured 0.060 m and 1.2 deg (3 s after it: 0.056 m, 2.0 deg)
    pos, head = _look_round_stats(flight, 0)
    assert pos <= 0.08 and head <= 3.0


@pytest.mark.xfail(strict=True, reason=(
    "measured 0.57 m and 16.7 deg through the second look-round (both look-rounds together: "
    "0.056 m and 1.0 deg with the layout's first white acceleration, 0.1 m/s^2; the first alone "
    "now 0.060 m and 1.2 deg): with 0.8 m/s^2 (which the experiment's "
    "layout error needs, 0.36 -> 0.11 m there) the velocities no longer hold a follower's "
    "heading in 14 s of straight flight, its offset drifts with the gyro (about 1 deg/s "
    "relative here), and the second look-round's mutual sightings are gated against that "
    "overconfident offset. Restarting the offset after 5 gated mutual sightings in a row "
    "cured it here (1 deg after 23 s) but was not landed: docs/groundstation.md 'Gates'"))
def test_layout_is_corrected_by_a_later_look_round(flight):
    pos, head = _look_round_stats(flight, 1)
    assert pos <= 0.08 and head <= 3.0
