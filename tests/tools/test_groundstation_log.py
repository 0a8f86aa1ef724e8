"""The ground station's own session log (groundstation/app.py SessionLog, issue 5) of a real flight
of three `blimp-sitl run` blimps, read by `blimp-log` (issue 9): message counts, systems and
duration agree with what pymavlink's mavlogdump.py reads from the same file, and every figure,
ground truth included, is drawn from it."""

from __future__ import annotations

import asyncio
import json
from collections import Counter

import pytest

from tests.tools import sitlflight
from tests.tools.conftest import run_cli
from tests.tools.test_mavlogdump import mavlogdump
from tests.tools.test_plot import plot_notes
from tools.blimp_log import pymavlink_shim

app = pytest.importorskip("groundstation.app", reason="the ground station (issue 5) is not built")
config = pytest.importorskip("groundstation.config")

FLY_S = 6.0


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """(session.tlog, truth.csv) of the ground station flying 3 SITL blimps, armed, for FLY_S."""
    folder = tmp_path_factory.mktemp("gs")
    sitlflight.build_firmware()
    sitl = sitlflight.Sitl(folder, blimps=3, duration_s=120.0)
    try:
        cfg = config.sitl_config(3, mavlink_port_base=sitl.mav_base,
                                 video_port_base=sitl.video_base)
        gs = app.GroundStation(cfg, log_dir=folder / "session", arm=True)
        asyncio.run(gs.run(FLY_S))
    finally:
        sitl.stop()
    return folder / "session" / "session.tlog", folder / "truth.csv"


@pytest.fixture(scope="module")
def theirs(session, tmp_path_factory):
    """mavlogdump.py's reading of the session log: (type, timestamp [s]) per message."""
    shim = pymavlink_shim.write(tmp_path_factory.mktemp("shim"))
    proc = mavlogdump(shim, "--dialect", "blimp", "--format", "json", session[0])
    return [(r["meta"]["type"], r["meta"]["timestamp"])
            for r in map(json.loads, proc.stdout.splitlines())]


def test_counts_and_duration_agree_with_mavlogdump(session, theirs):
    res = run_cli("summary", "--json", session[0])
    assert res.rc == 0, res.err
    summ = json.loads(res.out)
    ours = Counter()
    for s in summ["systems"]:
        ours.update(s["counts"])
    assert ours == Counter(t for t, _ in theirs)
    assert summ["file"]["records"] == len(theirs)
    times = [ts for _, ts in theirs]
    assert summ["duration_s"] == pytest.approx(max(times) - min(times), abs=1e-6)


def test_three_airships_flown_by_one_gcs(session):
    summ = json.loads(run_cli("summary", "--json", session[0]).out)
    kinds = {s["sysid"]: {c["type"] for c in s["components"].values()} for s in summ["systems"]}
    assert kinds == {1: {"MAV_TYPE_AIRSHIP"}, 2: {"MAV_TYPE_AIRSHIP"}, 3: {"MAV_TYPE_AIRSHIP"},
                     255: {"MAV_TYPE_GCS"}}
    # the ground station announced the roles: a leader from the first BLIMP_SWARM_ROLE on
    assert summ["leader"] and summ["leader"][0]["leader_from"] is None
    # it armed every blimp (BLIMP_STATE.armed == 1 from each)
    armed = run_cli("dump", session[0], "-f", "jsonl", "-t", "BLIMP_STATE", "-w", "armed==1")
    assert {json.loads(line)["sysid"] for line in armed.out.splitlines()} == {1, 2, 3}


def test_every_figure_from_the_session(session, tmp_path):
    tlog, truth = session
    res = run_cli("plot", tlog, "-o", tmp_path, "--truth", truth)
    assert res.rc == 0, res.err
    notes = plot_notes(res)
    assert notes["trajectories"] == notes["formation_area"] == "ground truth from truth.csv"
    for name in ("height", "attitude", "setpoint", "rotors"):
        assert notes[name] == ""                                    # data present, no note
