"""The swarm file (issue 5, "Build"): a valid file becomes typed dataclasses (eq 1 calibration
included), and every error names the file, the line and the key."""

from __future__ import annotations

import math

import pytest

from groundstation.config import ConfigError, Formation, load_swarm, parse_swarm, sitl_config

GOOD = """\
[swarm]
leader = 2

[formation]
d_setpoint_m = 1.8

[gains.yaw]
kp = 0.03

[[blimp]]
sysid = 1
mavlink = "udpout:10.0.0.11:14550"
camera = "http://10.0.0.11:81/stream"
[blimp.identity]
hue_range = [174, 6]
[blimp.calibration]
d0_m = 1.5
l0_f_px = 60.0

[[blimp]]
sysid = 2
mavlink = "udpout:10.0.0.12:14550"
camera = 0
l0_m = 0.5
[blimp.identity]
aruco_id = 2
[blimp.calibration]
focal_px = 300.0
principal_point_px = [161.0, 119.5]
"""


def test_good_file_gives_typed_config():
    cfg = parse_swarm(GOOD, "swarm.toml")
    assert cfg.order == (1, 2)
    assert cfg.initial_leader == 2
    assert cfg.formation.d_setpoint_m == 1.8
    assert cfg.gains.yaw.kp == 0.03
    assert cfg.gains.yaw.direct_acting  # a tuning file cannot flip a loop's sign
    b1, b2 = cfg.blimps
    assert b1.identity.hue_range == (174, 6) and b1.identity.aruco_id is None
    # eq (1): f = d0 * l0_f / L0 = 1.5 * 60 / 0.4
    assert b1.calibration.focal_px == pytest.approx(225.0)
    assert b1.calibration.principal_point_px == (160.0, 120.0)
    assert b2.camera == "0" and b2.l0_m == 0.5
    assert b2.calibration.focal_px == 300.0
    assert b2.calibration.principal_point_px == (161.0, 119.5)


def test_defaults_follow_the_paper():
    cfg = parse_swarm(GOOD.replace("d_setpoint_m = 1.8", ""), "swarm.toml")
    assert cfg.formation.d_setpoint_m == 1.5  # paper: d_setpoint = 1.5 m
    assert cfg.formation.psi_setpoint_rad == 0.0


ERROR_CASES = [
    # (name, edit of GOOD, line, key, words in the message)
    # a number where a string belongs
    ("mavlink_not_string", ('mavlink = "udpout:10.0.0.12:14550"', "mavlink = 12"), 22,
     "blimp[1].mavlink", "string"),
    # a misspelt key is refused, not ignored
    ("unknown_key", ("kp = 0.03", "kpp = 0.03"), 8, "gains.yaw.kpp", "unknown key"),
    # the same sysid twice
    ("duplicate_sysid", ("sysid = 2", "sysid = 1"), 21, "blimp[1].sysid", "already used"),
    # a hue outside OpenCV's 0..179
    ("hue_out_of_range", ("hue_range = [174, 6]", "hue_range = [174, 190]"), 15,
     "blimp[0].identity.hue_range", "[0, 180)"),
    # a negative distance setpoint
    ("negative_setpoint", ("d_setpoint_m = 1.8", "d_setpoint_m = -1.0"), 5,
     "formation.d_setpoint_m", "> 0"),
    # both ways of giving the focal length at once
    ("two_calibrations", ("focal_px = 300.0", "focal_px = 300.0\nd0_m = 1.0"), 28,
     "blimp[1].calibration.focal_px", "either"),
    # an identity with nothing to look for
    ("empty_identity", ("aruco_id = 2", "tinted = true"), 25, "blimp[1].identity",
     "hue_range and/or aruco_id"),
    # a leader that is not in the swarm
    ("unknown_leader", ("leader = 2", "leader = 7"), 2, "swarm.leader", "no blimp"),
    # a required key missing: the line of its table
    ("missing_camera", ('camera = "http://10.0.0.11:81/stream"\n', ""), 10, "blimp[0].camera",
     "missing"),
    # a formation shape that does not exist
    ("unknown_shape", ("d_setpoint_m = 1.8", 'd_setpoint_m = 1.8\nshape = "circle"'), 6,
     "formation.shape", "triangle, line, column, wedge, paper"),
    ("shape_not_text", ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nshape = 3"), 6,
     "formation.shape", ""),
    # a TOML syntax error keeps the parser's line
    ("syntax", ("sysid = 1", "sysid = = 1"), 11, "<syntax>", ""),
    # a handover nobody implements, a flag that is not a boolean, a zero timeout
    ("unknown_handover", ("d_setpoint_m = 1.8", 'd_setpoint_m = 1.8\nhandover = "pilot"'), 6,
     "formation.handover", "auto, operator"),
    ("keep_not_bool", ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nhandover_keep_tracks = 1"),
     6, "formation.handover_keep_tracks", "true or false"),
    ("zero_timeout", ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nswitch_timeout_s = 0"), 6,
     "formation.switch_timeout_s", "> 0"),
    # a brake beyond full stick, a negative brake gain
    ("brake_over_full_stick",
     ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nhandover_brake_max = 1.5"), 6,
     "formation.handover_brake_max", "[0.0, 1.0]"),
    ("negative_brake",
     ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nhandover_brake_per_m_s = -1"), 6,
     "formation.handover_brake_per_m_s", "[0.0, inf]"),
    # more of the leader's force than it was sent, a negative share
    ("thrust_feed_forward_over_one",
     ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nthrust_feed_forward = 1.5"), 6,
     "formation.thrust_feed_forward", "[0.0, 1.0]"),
    ("negative_thrust_feed_forward",
     ("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nthrust_feed_forward = -0.5"), 6,
     "formation.thrust_feed_forward", "[0.0, 1.0]"),
]


@pytest.mark.parametrize("name,edit,line,key,words", ERROR_CASES, ids=[c[0] for c in ERROR_CASES])
def test_errors_name_file_line_and_key(name, edit, line, key, words):
    old, new = edit
    assert old in GOOD
    text = GOOD.replace(old, new, 1)
    with pytest.raises(ConfigError) as info:
        parse_swarm(text, "swarm.toml")
    err = info.value
    assert (err.file, err.line, err.key) == ("swarm.toml", line, key), str(err)
    assert words in err.message
    assert str(err).startswith(f"swarm.toml:{line}: {key}: ")


def test_a_shape_is_read_and_the_default_is_the_triangle():
    assert parse_swarm(GOOD, "swarm.toml").formation.shape == "triangle"
    text = GOOD.replace("d_setpoint_m = 1.8", 'd_setpoint_m = 1.8\nshape = "wedge"')
    assert parse_swarm(text, "swarm.toml").formation.shape == "wedge"


def test_the_handover_is_read_and_the_default_is_automatic():
    f = parse_swarm(GOOD, "swarm.toml").formation
    assert (f.handover, f.handover_keep_tracks, f.switch_timeout_s) == ("auto", True, 10.0)
    text = GOOD.replace("d_setpoint_m = 1.8", 'd_setpoint_m = 1.8\nhandover = "operator"\n'
                        'handover_keep_tracks = false\nswitch_timeout_s = 6.5')
    f = parse_swarm(text, "swarm.toml").formation
    assert (f.handover, f.handover_keep_tracks, f.switch_timeout_s) == ("operator", False, 6.5)
    # the handover's brake: off by default (0), read where given
    assert (Formation().handover_brake_per_m_s, Formation().handover_brake_max) == (0.0, 0.45)
    text = GOOD.replace("d_setpoint_m = 1.8", "d_setpoint_m = 1.8\nhandover_brake_per_m_s = 2")
    assert parse_swarm(text, "swarm.toml").formation.handover_brake_per_m_s == 2.0


@pytest.mark.parametrize("key", ["handover_brake_per_m_s", "look_round_stick",
                                 "regroup_turn_max_rad", "search_directed_gain_per_rad",
                                 "edge_guard_rad"])
def test_a_zero_that_turns_a_feature_off_is_accepted(key):
    # docs/groundstation.md's swarm file: "0 = none", "0 = never" (they were refused as <= 0)
    text = GOOD.replace("d_setpoint_m = 1.8", f"d_setpoint_m = 1.8\n{key} = 0")
    assert getattr(parse_swarm(text, "swarm.toml").formation, key) == 0.0
    with pytest.raises(ConfigError, match="must be within"):
        parse_swarm(GOOD.replace("d_setpoint_m = 1.8", f"d_setpoint_m = 1.8\n{key} = -0.1"),
                    "swarm.toml")


def test_the_follow_tree_and_the_look_round_return_are_read():
    f = parse_swarm(GOOD, "swarm.toml").formation
    assert (f.tree_leader_children, f.tree_children, f.tree_depth_max,
            f.look_round_return) == (2, 2, 3, "auto")
    text = GOOD.replace("d_setpoint_m = 1.8", 'd_setpoint_m = 1.8\ntree_leader_children = 3\n'
                        'tree_children = 1\ntree_depth_max = 2\nlook_round_return = "on"')
    f = parse_swarm(text, "swarm.toml").formation
    assert (f.tree_leader_children, f.tree_children, f.tree_depth_max,
            f.look_round_return) == (3, 1, 2, "on")


@pytest.mark.parametrize("line,words", [
    ("tree_children = 0", "must be within [1, 32]"),
    ("tree_depth_max = 2.5", "expected an integer"),
    ('look_round_return = "sometimes"', "unknown look_round_return 'sometimes'"),
])
def test_a_bad_tree_or_look_round_key_is_a_clear_error(line, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        parse_swarm(GOOD.replace("d_setpoint_m = 1.8", f"d_setpoint_m = 1.8\n{line}"),
                    "swarm.toml")


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_swarm(tmp_path / "nope.toml")
    assert info.value.file.endswith("nope.toml")


def test_sitl_defaults_match_blimp_sitl_run():
    cfg = sitl_config(3)
    assert [b.mavlink_url for b in cfg.blimps] == [
        "udpout:127.0.0.1:14561", "udpout:127.0.0.1:14562", "udpout:127.0.0.1:14563"]
    assert cfg.blimps[2].camera == "http://127.0.0.1:8603/stream.mjpg"
    # the contract camera: 320 px wide, 70 deg horizontal field of view
    assert cfg.blimps[0].calibration.hfov_rad == pytest.approx(math.radians(70.0))
    # every blimp has its own hue range
    assert len({b.identity.hue_range for b in cfg.blimps}) == 3


def test_the_latency_predictor_is_read_from_gains():
    # [gains] latency_compensation and the airframe model of groundstation/delay.py
    assert sitl_config(3).gains.latency_compensation
    text = GOOD.replace("[gains.yaw]", "[gains]\nlatency_compensation = false\n"
                        "yaw_inertia_kg_m2 = 0.006\nyaw_fin_damping_nm_s2 = 0\n\n[gains.yaw]")
    g = parse_swarm(text, "swarm.toml").gains
    assert (g.latency_compensation, g.yaw_inertia_kg_m2, g.yaw_fin_damping_nm_s2) == \
        (False, 0.006, 0.0)
    for line, words in (("latency_compensation = 1", "expected true or false"),
                        ("yaw_inertia_kg_m2 = 0", "must be > 0"),
                        ("yaw_drag_nm_s2 = -0.001", "must be within")):
        with pytest.raises(ConfigError, match=words):
            parse_swarm(GOOD.replace("[gains.yaw]", f"[gains]\n{line}\n\n[gains.yaw]"),
                        "swarm.toml")
