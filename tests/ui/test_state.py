"""The UI's pure parts, without a browser: the top view's placement of the formation from camera
tracks, the ground-truth CSV follower, and the command token (commands from a browser without it
are refused when the UI is bound off loopback).
"""

from __future__ import annotations

import math

import pytest

from blimpspec.truth import parse_pose
from groundstation.ui.state import place_formation
from groundstation.ui.truth import TruthTail


@pytest.mark.parametrize("tracks, yaw, want", [
    # follower 2 heading north sees leader 1 dead ahead 1.5 m from its camera: 1.5 + 0.4 behind
    ({(2, 1): (1.5, 0.0)}, {1: 0.0, 2: 0.0}, {2: (-1.9, 0.0)}),
    # heading east, leader 30 deg to its right
    ({(2, 1): (2.0, math.radians(30))}, {1: 0.0, 2: math.pi / 2},
     {2: (-2.0 * math.cos(math.radians(120)), -0.4 - 2.0 * math.sin(math.radians(120)))}),
    # nobody sees 2, but the leader sees it 1 m ahead: placed by the leader's track
    ({(1, 2): (1.0, 0.0)}, {1: 0.0, 2: 1.0}, {2: (1.4, 0.0)}),
    # a chain: 3 sees 2, 2 sees 1
    ({(2, 1): (1.5, 0.0), (3, 2): (1.5, 0.0)}, {}, {2: (-1.9, 0.0), 3: (-3.8, 0.0)}),
    # no track at all: only the leader is placed
    ({}, {}, {}),
])
def test_formation_is_placed_from_the_tracks(tracks, yaw, want):
    got = place_formation((1, 2, 3), 1, tracks, yaw, {1: 0.4, 2: 0.4, 3: 0.4},
                          {2: 1, 3: 2})
    assert got[1]["n"] == 0.0 and got[1]["e"] == 0.0
    assert set(got) == {1} | set(want)
    for s, (n, e) in want.items():
        assert got[s]["n"] == pytest.approx(n, abs=1e-3)
        assert got[s]["e"] == pytest.approx(e, abs=1e-3)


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
