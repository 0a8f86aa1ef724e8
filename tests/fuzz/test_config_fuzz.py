"""Fuzzing of the ground station's swarm-file parsing (groundstation/config.py; issue 10 "also fuzz
the ground station's config parsing") with hypothesis: random text, a valid swarm file mutated line
by line with hostile TOML values (NaN, Inf, huge integers, wrong types, tables where numbers go),
and random bytes in a file. Whatever the input, the parser returns a config or raises its own
ConfigError whose message starts with the file's name; nothing else escapes.
"""

from __future__ import annotations

import json

import pytest

hypothesis = pytest.importorskip(
    "hypothesis", reason="hypothesis is not installed: it is pinned in pyproject.toml [test] "
    "(hypothesis==6.170.15); run tools/setup.sh venv")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from groundstation.config import ConfigError, SwarmConfig, load_swarm, parse_swarm  # noqa: E402

FILE = "fuzz/swarm.toml"
# Deterministic (the same examples on every run) and without a database in the tree.
FUZZ = settings(max_examples=200, derandomize=True, database=None, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

# Found by these tests (fixed in groundstation/config.py): a file that is not UTF-8 raised
# UnicodeDecodeError instead of ConfigError.

BASE = """\
[swarm]
leader = 1
gcs_sysid = 250
signing_key_hex = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f"

[formation]
d_setpoint_m = 1.5
slot_bearing_rad = 0.2
control_rate_hz = 20.0

[gains]
mass_kg = 0.3
[gains.distance]
kp = 0.5
out_min = -0.3
out_max = 0.3

[[blimp]]
sysid = 1
mavlink = "udpout:127.0.0.1:14561"
camera = "http://127.0.0.1:8601/stream.mjpg"
l0_m = 0.4
[blimp.identity]
hue_range = [0, 10]
aruco_id = 1
tinted = true
[blimp.calibration]
d0_m = 1.5
l0_f_px = 60.0
image_size_px = [320, 240]

[[blimp]]
sysid = 2
mavlink = "udpout:127.0.0.1:14562"
camera = 1
[blimp.identity]
aruco_id = 2
[blimp.calibration]
focal_px = 230.0
principal_point_px = [160.0, 120.0]
"""
BASE_LINES = BASE.splitlines()


def check(text: str, file: str = FILE) -> None:
    """The property: a config, or ConfigError naming the file; any other exception fails."""
    try:
        cfg = parse_swarm(text, file)
    except ConfigError as e:
        assert e.file == file
        assert str(e).startswith(file + ":"), str(e)
        return
    assert isinstance(cfg, SwarmConfig) and cfg.blimps


def toml_string(s: str) -> str:
    return json.dumps(s)  # a JSON string (\\uXXXX escapes) is a TOML basic string


scalars = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1).map(str),
    st.integers().map(str),  # beyond 64 bits: tomllib accepts them, the parser must too
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.sampled_from(["nan", "-nan", "inf", "-inf", "+inf", "1e999", "-0.0", "0x7fffffff",
                     "true", "false", "1979-05-27T07:32:00Z", "07:32:00", "1979-05-27", '""',
                     '"  "', "[]", "{}", "[[]]", "[1, 2]", "[1.5, 2]", "[true, 1]", "[0, 200]",
                     "[-1, 5]", "[0, 0]", '["a", "b"]', "{kp = 1}", "{}", "0", "-1", "255", "256",
                     "1", "2"]),
    st.text(max_size=20).map(toml_string),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
        st.dictionaries(st.sampled_from(["kp", "sysid", "a", "x"]), inner, max_size=3).map(
            lambda d: "{" + ", ".join(f"{k} = {v}" for k, v in d.items()) + "}")),
    max_leaves=6)
KEYS = ["sysid", "mavlink", "camera", "identity", "calibration", "hue_range", "aruco_id",
        "focal_px", "d0_m", "l0_f_px", "principal_point_px", "image_size_px", "leader", "kp",
        "out_min", "out_max", "blimp", "gains", "formation", "swarm", "signing_key_hex",
        "tinted", "mass_kg", "distance", "yaw", "l0_m", "unknown"]
HEADERS = ["[swarm]", "[formation]", "[gains]", "[gains.yaw]", "[gains.distance]", "[[blimp]]",
           "[blimp.identity]", "[blimp.calibration]", "[blimp]", "[[gains]]", "[[blimp.identity]]",
           "[blimp.identity.x]", "[swarm.leader]"]


@st.composite
def mutated(draw) -> str:
    lines = list(BASE_LINES)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["value", "value", "value", "key", "delete", "duplicate",
                                   "header", "insert", "truncate"]))
        k = draw(st.integers(0, len(lines) - 1)) if lines else 0
        if op == "value" and lines and "=" in lines[k]:
            lines[k] = lines[k].split("=", 1)[0] + "= " + draw(values)
        elif op == "key" and lines and "=" in lines[k]:
            lines[k] = draw(st.sampled_from(KEYS)) + " =" + lines[k].split("=", 1)[1]
        elif op == "delete" and lines:
            del lines[k]
        elif op == "duplicate" and lines:
            lines.insert(k, lines[k])
        elif op == "header":
            lines.insert(k, draw(st.sampled_from(HEADERS)))
        elif op == "insert":
            lines.insert(k, draw(st.sampled_from(KEYS)) + " = " + draw(values))
        elif op == "truncate":
            text = "\n".join(lines)
            lines = text[: draw(st.integers(0, len(text)))].splitlines()
    return "\n".join(lines) + "\n"


def test_base_document_is_valid():
    # the mutations start from a file the parser takes (else they would only test the errors)
    cfg = parse_swarm(BASE, FILE)
    assert cfg.order == (1, 2) and cfg.signing_key == bytes(range(32))


@FUZZ
@given(st.text(max_size=400))
def test_random_text_gives_config_or_config_error(text):
    check(text)


@FUZZ
@given(mutated())
def test_mutated_swarm_file_gives_config_or_config_error(text):
    check(text)


@FUZZ
@given(st.lists(st.sampled_from(BASE_LINES + HEADERS), max_size=40))
def test_shuffled_lines_give_config_or_config_error(lines):
    check("\n".join(lines) + "\n")


@FUZZ
@given(data=st.data())
def test_any_bytes_in_a_file_give_config_or_config_error(tmp_path, data):
    # what is on the disk: valid text with bytes changed (bad UTF-8 included), or random bytes
    raw = BASE.encode()
    if data.draw(st.booleans()):
        raw = data.draw(st.binary(max_size=300))
    else:
        for _ in range(data.draw(st.integers(1, 4))):
            at = data.draw(st.integers(0, len(raw) - 1))
            raw = raw[:at] + data.draw(st.binary(min_size=1, max_size=3)) + raw[at + 1:]
    path = tmp_path / "swarm.toml"
    path.write_bytes(raw)
    try:
        cfg = load_swarm(path)
    except ConfigError as e:
        assert e.file == str(path) and str(e).startswith(str(path) + ":"), str(e)
        return
    assert cfg.blimps


CASES = [
    # (case, text) each must give a ConfigError naming the file
    ("nan_gain", BASE.replace("kp = 0.5", "kp = nan")),
    ("huge_sysid", BASE.replace("sysid = 2", "sysid = 99999999999999999999999")),
    ("table_for_number", BASE.replace("focal_px = 230.0", "focal_px = {a = 1}")),
    ("blimp_not_array", BASE.replace("[[blimp]]", "[blimp]", 1)),
    ("zero_image", BASE.replace("image_size_px = [320, 240]", "image_size_px = [0, 0]")),
    ("hex_key_short", BASE.replace('"000102', '"02')),
]


@pytest.mark.parametrize("case,text", CASES, ids=[c[0] for c in CASES])
def test_hostile_values_give_config_error(case, text):
    with pytest.raises(ConfigError) as info:
        parse_swarm(text, FILE)
    assert str(info.value).startswith(FILE + ":")


# Found by these tests (fixed in groundstation/config.py): +-inf was accepted where a key had no
# explicit bounds (distance, rate, mass, gain, focal length).
INFINITE = [
    # (case, text) an infinite value where only a finite one makes sense
    ("inf_distance", BASE.replace("d_setpoint_m = 1.5", "d_setpoint_m = inf")),
    ("inf_control_rate", BASE.replace("control_rate_hz = 20.0", "control_rate_hz = inf")),
    ("inf_mass", BASE.replace("mass_kg = 0.3", "mass_kg = inf")),
    ("inf_kp", BASE.replace("kp = 0.5", "kp = inf")),
    ("inf_focal", BASE.replace("focal_px = 230.0", "focal_px = inf")),
    ("inf_l0", BASE.replace("l0_m = 0.4", "l0_m = inf")),
]


@pytest.mark.parametrize("case,text", INFINITE, ids=[c[0] for c in INFINITE])
def test_infinite_values_give_config_error(case, text):
    with pytest.raises(ConfigError) as info:
        parse_swarm(text, FILE)
    assert str(info.value).startswith(FILE + ":")




def test_file_not_utf8_gives_config_error(tmp_path):
    path = tmp_path / "swarm.toml"
    path.write_bytes(BASE.encode().replace(b"sysid = 1", b"sysid = \xff"))
    with pytest.raises(ConfigError) as info:
        load_swarm(path)
    assert str(info.value).startswith(str(path) + ":")
