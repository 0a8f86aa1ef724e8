"""The UI's pure parts, without a browser: the top view drawn from the swarm layout, the
ground-truth CSV follower, and the command token (commands from a browser without it are refused
when the UI is bound off loopback).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from blimpspec.truth import parse_pose
from groundstation.layout import BlimpEstimate, LayoutEstimate
from groundstation.ui.state import top_view
from groundstation.ui.truth import TruthTail


def _blimp(s, x, y, heading, sigma, placed=True, observable=True):
    cov = np.diag([sigma**2, sigma**2, 0.01])
    return BlimpEstimate(s, x, y, heading, 1.2, cov, 0.01, placed, observable, sigma, 0.1)


@pytest.mark.parametrize("blimps, want", [
    # the leader at the centre pointing up; 2 behind it to the right, turned 30 deg right
    ({1: _blimp(1, 0.0, 0.0, 0.0, 0.0), 2: _blimp(2, -1.5, 0.4, math.radians(30), 0.05)},
     {1: (0.0, 0.0, 0.0, True), 2: (-1.5, 0.4, math.radians(30), True)}),
    # placed but not observable (its heading unknown): drawn, flagged
    ({1: _blimp(1, 0.0, 0.0, 0.0, 0.0), 2: _blimp(2, -1.5, 0.0, 0.0, 0.1, observable=False)},
     {1: (0.0, 0.0, 0.0, True), 2: (-1.5, 0.0, 0.0, False)}),
    # never placed, or placed too vaguely: not drawn (the page lists it as not placed)
    ({1: _blimp(1, 0.0, 0.0, 0.0, 0.0), 2: _blimp(2, 0.0, 0.0, 0.0, 50.0, placed=False),
      3: _blimp(3, -2.0, 1.0, 0.0, 1.5, observable=False)},
     {1: (0.0, 0.0, 0.0, True)}),
])
def test_top_view_is_the_layout_in_the_leaders_frame(blimps, want):
    got = top_view(LayoutEstimate(3.0, 1, blimps))
    assert set(got) == set(want)
    for s, (n, e, yaw, observable) in want.items():
        assert got[s]["n"] == pytest.approx(n, abs=1e-3)
        assert got[s]["e"] == pytest.approx(e, abs=1e-3)
        assert got[s]["yaw"] == pytest.approx(yaw, abs=1e-3)
        assert got[s]["observable"] is observable
    assert top_view(None) == {}


ROW = "pose,{t},{s},1.0,2.0,-1.5,0,0,0.5,0,0,0,0,0,0,0.1,0.2,0.3,0.4\n"


def test_truth_tail_follows_a_growing_and_restarted_file(tmp_path):
    path = tmp_path / "truth.csv"
    tail = TruthTail(path)
    assert tail.poll() == {}                      # no file yet
    path.write_text("# header\n" + ROW.format(t=1000, s=1) + ROW.format(t=1000, s=2)[:20])
    poses = tail.poll()
    assert set(poses) == {1} and poses[1].height_m == 1.5 and poses[1].yaw_rad == 0.5
    with open(path, "a") as f:                    # the rest of the half-written row
        f.write(ROW.format(t=1000, s=2)[20:])
    assert set(tail.poll()) == {1, 2}
    path.write_text(ROW.format(t=5, s=3))        # a new simulator run
    assert set(tail.poll()) == {3}
    assert parse_pose("collision,1,2,wall,0.1") is None
    assert parse_pose("pose,1,2,x") is None


def test_commands_need_the_token_off_loopback():
    from groundstation.app import GroundStation
    from groundstation.config import sitl_config
    from groundstation.ui.server import Client, UiOptions, UiServer

    gs = GroundStation(sitl_config(3))
    try:
        ui = UiServer(gs, UiOptions(host="0.0.0.0", port=0))
        assert ui.opt.token
        for cmd in ({"type": "estop"}, {"type": "leader", "sysid": 2},
                    {"type": "sticks", "forward": 1.0}, {"type": "arm_all"}):
            reply = ui.handle_command(Client(None, controls=False), cmd)
            assert reply["type"] == "refused", cmd
        assert gs.operator.poll(gs.pipeline.operator_view(0.0)).leader_request == 0
        # with the token: taken
        assert ui.handle_command(Client(None, controls=True),
                                 {"type": "leader", "sysid": 2}) is None
        assert gs.operator.poll(gs.pipeline.operator_view(0.0)).leader_request == 2
        assert UiServer(gs, UiOptions(host="127.0.0.1")).opt.token is None
    finally:
        for link in gs.links.values():
            link.close()


def test_truth_tail_reads_the_room(tmp_path):
    from blimpspec.truth import parse_room, room_line
    path = tmp_path / "truth.csv"
    path.write_text("# header\n" + room_line(30.0, 20.0, 6.0) + ROW.format(t=1000, s=1))
    tail = TruthTail(path)
    tail.poll()
    assert tail.room == (30.0, 20.0, 6.0)
    path.write_text("# an old file, no room line\n" + ROW.format(t=5, s=1))   # a new run
    tail.poll()
    assert tail.room is None
    for bad in ("# room_m=-1,2,3", "# room_m=1,nan,3", "# room_m=1,2", "# room_m=a,b,c"):
        assert parse_room(bad) is None, bad
