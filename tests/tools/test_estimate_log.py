"""The ground station logs its follower estimates (groundstation/app.py EstimateRecorder): the real
GroundStation flies three simulated blimps (real firmware, World cameras) in lockstep with a
session log; at every control step its tlog holds, from system 255 component 155, the leader, each
follower's track validity (v_<obs>_<tgt>) and its estimated distance and bearing (d_, psi_), which
are what the pipeline estimated at that step; `blimp-log plot` draws them, and the tlog holds the
ground station's outgoing messages too."""

from __future__ import annotations

import json
import math

import pytest

from tests.tools.conftest import run_cli
from tests.tools.test_plot import plot_notes
from tools.blimp_log import plot
from tools.blimp_log.reader import TlogReader

world_mod = pytest.importorskip("sitl.world", reason="the simulator is not built")
pytest.importorskip("groundstation.app", reason="the ground station (issue 5) is not built")

FLY_S = 6.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """(session.tlog, {(time_ms, observer, target): (valid, distance, bearing)} as the pipeline
    estimated them at each control step, {time_ms: leader}, control steps). The real
    GroundStation's own schedule (tick) flies, clocked by the World, with cameras."""
    from tests.reliability.conftest import lockstep_gs

    folder = tmp_path_factory.mktemp("gs")
    seen, leaders = {}, {}

    def note(now, setpoints):
        ms = int(round(now * 1e6)) // 1000
        swarm = gs.pipeline.swarm
        leaders[ms] = swarm.leader
        for obs in gs.cfg.order:
            tgt = swarm.follows(obs)
            if tgt:
                est = gs.pipeline.estimate(obs, tgt, now)
                seen[(ms, obs, tgt)] = (est is not None and est.valid,
                                        None if est is None else est.distance_m,
                                        None if est is None else est.bearing_rad)

    with world_mod.World(3, seed=2, scenario="vee", livery="tinted") as world:
        session, _ = lockstep_gs(world, 3, log_dir=folder, cameras=True)
        gs = session.gs
        gs.control_hooks.append(note)
        session.run(FLY_S)
        gs.log.close()
    return folder / "session.tlog", seen, leaders, gs.stats.control_steps


def records(tlog, dialect) -> dict:
    """{(type, name, time_boot_ms): value} of the estimate records (system 255, component 155)."""
    out = {}
    for rec in TlogReader(tlog, dialect):
        m = rec.msg
        if m.get_type() in ("NAMED_VALUE_INT", "NAMED_VALUE_FLOAT"):
            assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 155)
            out[(m.get_type(), m.name, m.time_boot_ms)] = m.value
    return out


def test_every_control_step_has_its_leader_record(flight, dialect):
    tlog, _, leaders, steps = flight
    got = {ms: v for (kind, name, ms), v in records(tlog, dialect).items() if name == "leader"}
    assert len(got) == steps == len(leaders) and got == leaders


def test_records_are_what_the_pipeline_estimated(flight, dialect):
    tlog, seen, leaders, _ = flight
    rec = records(tlog, dialect)
    with_track = 0
    for (ms, obs, tgt), (valid, d, psi) in seen.items():
        assert rec[("NAMED_VALUE_INT", f"v_{obs}_{tgt}", ms)] == int(valid)
        if d is None:                       # no track at all: no estimate records
            assert ("NAMED_VALUE_FLOAT", f"d_{obs}_{tgt}", ms) not in rec
            continue
        with_track += 1
        # float32 on the wire
        assert rec[("NAMED_VALUE_FLOAT", f"d_{obs}_{tgt}", ms)] == pytest.approx(d, rel=1e-6)
        assert rec[("NAMED_VALUE_FLOAT", f"psi_{obs}_{tgt}", ms)] == pytest.approx(
            psi, rel=1e-6, abs=1e-7)
    # both followers held a valid track of the leader for most of the flight
    assert with_track > 0.8 * len(seen) and sum(v for v, _, _ in seen.values()) > 0.7 * len(seen)
    # and nothing else: a leader per step, a v_ per follower and step, d_ and psi_ per track
    assert len(rec) == len(leaders) + len(seen) + 2 * with_track


def test_follower_figure_is_drawn_from_the_log(flight, dialect, tmp_path):
    tlog, seen, _, _ = flight
    res = run_cli("plot", tlog, "-o", tmp_path)
    assert res.rc == 0, res.err
    assert plot_notes(res)["follower"] == ""                    # data present, no note
    c = plot.collect(TlogReader(tlog, dialect))
    for obs, tgt in {(o, t) for _, o, t in seen}:
        expected = [d for (ms, o, t), (_, d, _) in sorted(seen.items())
                    if (o, t) == (obs, tgt) and d is not None]
        s = c.series.get((obs, f"est_d_{tgt}"))
        assert s is not None and list(s.v) == pytest.approx(expected, rel=1e-6)
        assert all(math.isfinite(v) for v in s.v) and len(s) > 50


def test_the_log_holds_what_the_ground_station_sent(flight):
    tlog = flight[0]
    summ = json.loads(run_cli("summary", "--json", tlog).out)
    gcs = next(s for s in summ["systems"] if s["sysid"] == 255)
    for kind in ("BLIMP_SETPOINT", "BLIMP_SWARM_ROLE", "COMMAND_LONG", "HEARTBEAT"):
        assert gcs["counts"].get(kind, 0) > 0, kind
    assert summ["leader"] and summ["leader"][0]["leader_from"] is None
