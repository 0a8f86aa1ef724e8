"""The ground station logs its follower estimates (groundstation/app.py EstimateRecorder): the real
GroundStation flies three simulated blimps (real firmware, World cameras) in lockstep with a
session log; at every control step its tlog holds, from system 255 component 155, the leader, each
follower's track validity (v_<obs>_<tgt>) and its estimated distance and bearing (d_, psi_), every
blimp's place in the swarm layout (lx_, ly_, lh_, lo_) and each follower's formation mode (fm_),
which are what the pipeline estimated at that step (the layout: the very estimate the formation
used, not made again); `blimp-log plot` draws them, and the tlog holds the ground station's
outgoing messages too."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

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
    estimated them at each control step, {time_ms: leader}, control steps, Layout). The real
    GroundStation's own schedule (tick) flies, clocked by the World, with cameras."""
    from tests.reliability.conftest import lockstep_gs

    folder = tmp_path_factory.mktemp("gs")
    seen, leaders = {}, {}
    lay = Layout({}, {}, [0], [])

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
        layout = gs.pipeline._layout_now          # the one the formation flew by at this step
        for s, b in (layout.blimps.items() if layout is not None else ()):
            lay.places[(ms, s)] = (b.x_m, b.y_m, b.heading_rad,
                                   2 if b.observable else 1 if b.placed else 0)
        for s in gs.cfg.order:
            if gs.pipeline.status[s].slot_mode:
                lay.modes[(ms, s)] = gs.pipeline.status[s].slot_mode

    with world_mod.World(3, seed=2, scenario="vee", livery="tinted") as world:
        session, _ = lockstep_gs(world, 3, log_dir=folder, cameras=True)
        gs = session.gs
        gs.control_hooks.append(note)
        estimate = gs.pipeline.layout.estimate

        def counted(*args, **kwargs):
            lay.estimates[0] += 1
            return estimate(*args, **kwargs)

        gs.pipeline.layout.estimate = counted
        set_latency = gs.pipeline.set_latency

        def latency_noted(sysid, value):
            changed = set_latency(sysid, value)
            if changed:
                lay.latencies.append((sysid, gs.pipeline.latency_s[sysid]))
            return changed

        gs.pipeline.set_latency = latency_noted
        session.run(FLY_S)
        gs.log.close()
    return folder / "session.tlog", seen, leaders, gs.stats.control_steps, lay


@dataclass
class Layout:
    places: dict      # {(time_ms, sysid): (x, y, heading, 0/1/2)} from the step's layout
    modes: dict       # {(time_ms, sysid): "slot" | "separating" | "fallback"}
    estimates: list   # [layout estimates made during the flight]
    latencies: list   # [(sysid, latency)] each time the latency the pipeline takes changed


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
    tlog, _, leaders, steps, _ = flight
    got = {ms: v for (kind, name, ms), v in records(tlog, dialect).items() if name == "leader"}
    assert len(got) == steps == len(leaders) and got == leaders


def test_records_are_what_the_pipeline_estimated(flight, dialect):
    tlog, seen, leaders, _, lay = flight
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
    # and nothing else: a leader per step, a v_ per follower and step, d_ and psi_ per track,
    # four layout records per blimp the layout holds and step, an fm_ per follower in formation,
    # and a lat_ per change of a link's latency
    assert len(rec) == len(leaders) + len(seen) + 2 * with_track + 4 * len(lay.places) + len(
        lay.modes) + len(lay.latencies)


def test_a_latency_record_is_written_each_time_the_latency_taken_changes(flight, dialect):
    # lat_<k> (docs/mavlink-tools.md): what blimp-log replay feeds the own-motion model
    tlog, _, _, _, lay = flight
    got = [(int(m.name[4:]), m.value) for m in (r.msg for r in TlogReader(tlog, dialect))
           if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.startswith("lat_")]
    assert got == lay.latencies and {s for s, _ in got} == {1, 2, 3}
    assert all(0.0 < v < 0.05 for _, v in got)        # the wifi radio's few ms, each way


MODE_CODE = {"fallback": 0, "slot": 1, "separating": 2}     # docs/mavlink-tools.md fm_<k>


def test_layout_records_are_the_layout_the_formation_used(flight, dialect):
    tlog, _, leaders, steps, lay = flight
    rec = records(tlog, dialect)
    for (ms, s), (x, y, h, placed) in lay.places.items():
        assert rec[("NAMED_VALUE_FLOAT", f"lx_{s}", ms)] == pytest.approx(x, rel=1e-6, abs=1e-6)
        assert rec[("NAMED_VALUE_FLOAT", f"ly_{s}", ms)] == pytest.approx(y, rel=1e-6, abs=1e-6)
        assert rec[("NAMED_VALUE_FLOAT", f"lh_{s}", ms)] == pytest.approx(h, rel=1e-6, abs=1e-6)
        assert rec[("NAMED_VALUE_INT", f"lo_{s}", ms)] == placed
    # every blimp at every step, and the layout came to place the followers (not all zeros)
    assert len(lay.places) == 3 * steps
    # (here the followers start unplaced, 0, and become observable, 2, within the flight)
    assert {p for (_, s), (_, _, _, p) in lay.places.items() if s != 1} >= {0, 2}
    # the records did not make the layout again: one estimate per control step, the formation's
    assert lay.estimates[0] == steps


def test_mode_records_are_each_followers_formation_mode(flight, dialect):
    tlog, seen, leaders, _, lay = flight
    rec = records(tlog, dialect)
    got = {(ms, int(name[3:])): v for (kind, name, ms), v in rec.items()
           if name.startswith("fm_")}
    assert got == {k: MODE_CODE[m] for k, m in lay.modes.items()}
    # only followers, and only while they fly in formation (a valid track of their target)
    assert all(leaders[ms] != s for ms, s in got)
    assert all(seen[(ms, s, t)][0] for (ms, s, t) in seen if (ms, s) in got)
    assert len(got) > 0.5 * len(seen)
    assert set(got.values()) >= {0, 1}     # fallback until the layout places them, then slot


def test_follower_figure_is_drawn_from_the_log(flight, dialect, tmp_path):
    tlog, seen, _, _, _ = flight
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
