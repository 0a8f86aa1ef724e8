"""The MAVLink parameter protocol of the firmware (firmware/modules/link.c, issue 3 "Parameters";
https://mavlink.io/en/services/parameter.html): PARAM_REQUEST_LIST streams every parameter, paced;
PARAM_REQUEST_READ by name and by index; PARAM_SET answered with PARAM_VALUE (the new value, or the
unchanged one with a STATUSTEXT when refused); int parameters C-cast into the float field; a set
survives a reboot once saved. pymavlink is the ground station.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.firmware import linkbus as lb

GEN_DIR = Path(__file__).resolve().parents[2] / "build" / "firmware" / "gen"


@pytest.fixture
def blimp(fwlib, dialect):
    b = lb.Blimp(lb.bind(fwlib), dialect).boot()
    b.step(0.1)
    b.recv(lb.RADIO), b.recv(lb.WIRED)
    return b


@pytest.fixture
def mav(dialect):
    return lb.gcs(dialect)


@pytest.fixture(scope="module")
def table():
    return json.loads((GEN_DIR / "params.json").read_text())["params"]


def values(msgs) -> list:
    return lb.of_type(msgs, "PARAM_VALUE")


def test_list_streams_every_parameter_paced(blimp, mav, dialect, table):
    blimp.send(mav.param_request_list_encode(1, 1).pack(mav), steps=0)
    got, per_window = [], []
    for _ in range(round(len(table) * 0.02 / 0.1) + 10):  # 100 ms windows
        blimp.step(0.1)
        window = values(blimp.recv())
        per_window.append(len(window))
        got += window
    # one PARAM_VALUE per 20 ms at most: the radio is not flooded
    assert max(per_window) <= 5
    assert [m.param_index for m in got] == list(range(len(table)))
    for m, p in zip(got, table, strict=True):
        assert m.param_id == p["name"]
        assert m.param_count == len(table)
        # every value as REAL32, integers too (issue 20): every station decodes it alike
        assert m.param_type == dialect.MAV_PARAM_TYPE_REAL32
        assert m.param_value == pytest.approx(p["default"], rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("ptype", ["int32", "uint8"])
def test_int_parameter_is_sent_as_real32(blimp, mav, dialect, table, ptype):
    p = next(p for p in table if p["type"] == ptype)
    blimp.send(mav.param_request_read_encode(1, 1, p["name"].encode(), -1).pack(mav))
    (m,) = values(blimp.recv())
    # REAL32: the float is the integer's value (not its bit pattern, not a C cast to decode)
    assert m.param_value == float(p["default"])
    assert m.param_type == dialect.MAV_PARAM_TYPE_REAL32


READS = [
    # (case, how the parameter is named in the request)
    ("by_name", "name"),
    ("by_index", "index"),
]


@pytest.mark.parametrize("case,how", READS, ids=[r[0] for r in READS])
def test_read_one_parameter(blimp, mav, table, case, how):
    p = table[len(table) // 2]
    name, index = (p["name"].encode(), -1) if how == "name" else (b"", p["index"])
    blimp.send(mav.param_request_read_encode(1, 1, name, index).pack(mav))
    (m,) = values(blimp.recv())
    assert (m.param_id, m.param_index) == (p["name"], p["index"])
    assert m.param_value == pytest.approx(p["default"], rel=1e-6, abs=1e-9)


def test_read_unknown_gets_no_answer(blimp, mav, table):
    blimp.send(mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1).pack(mav))
    blimp.send(mav.param_request_read_encode(1, 1, b"", len(table)).pack(mav))
    assert values(blimp.recv()) == []


def test_set_is_answered_with_new_value_on_every_port(blimp, mav, dialect, table):
    p = next(p for p in table if p["type"] == "float" and p["max"] > p["default"])
    new = (p["default"] + p["max"]) / 2
    blimp.send(lb.param_set(mav, p["name"], new, dialect.MAV_PARAM_TYPE_REAL32))
    for port in (lb.RADIO, lb.WIRED):
        (m,) = values(blimp.recv(port))
        assert m.param_id == p["name"] and m.param_value == pytest.approx(new, rel=1e-6)
    assert blimp.lib.param_get(p["index"]) == pytest.approx(new, rel=1e-6)


def _float_param(table):
    return next(p for p in table if p["type"] == "float" and p["max"] > p["default"] > p["min"])


def _int_param(table):
    return next(p for p in table if p["type"] == "int32" and p["max"] > p["default"])


REFUSED = [
    # (case, parameter picker, value, words of the STATUSTEXT)
    ("nan", _float_param, lambda p: math.nan, "NaN"),
    ("inf", _float_param, lambda p: math.inf, "NaN/Inf"),
    ("above_max", _float_param, lambda p: p["max"] * 2 + 1, "out of range"),
    ("below_min", _float_param, lambda p: p["min"] - abs(p["min"]) - 1, "out of range"),
    ("int_fraction", _int_param, lambda p: p["default"] + 0.5, "not an integer"),
]


@pytest.mark.parametrize("case,which,value,words", REFUSED, ids=[r[0] for r in REFUSED])
def test_refused_set_answers_unchanged_value(blimp, mav, dialect, table, case, which, value, words):
    p = which(table)
    blimp.send(lb.param_set(mav, p["name"], value(p), dialect.MAV_PARAM_TYPE_REAL32))
    msgs = blimp.recv()
    (m,) = values(msgs)
    assert m.param_id == p["name"]
    assert m.param_value == pytest.approx(p["default"], rel=1e-6, abs=1e-9)
    assert any(p["name"] in t and words in t for t in lb.texts(msgs))
    assert blimp.lib.param_get(p["index"]) == pytest.approx(p["default"], rel=1e-6, abs=1e-9)
    assert blimp.stats().param_sets_refused == 1


def test_set_unknown_gets_statustext_only(blimp, mav, dialect):
    blimp.send(lb.param_set(mav, "NO_SUCH_PARAM", 1.0, dialect.MAV_PARAM_TYPE_REAL32))
    msgs = blimp.recv()
    assert values(msgs) == []
    assert any("NO_SUCH_PARAM" in t for t in lb.texts(msgs))


def test_set_survives_a_reboot_once_saved(blimp, mav, dialect, table):
    p = _float_param(table)
    new = (p["default"] + p["max"]) / 2
    blimp.send(lb.param_set(mav, p["name"], new, dialect.MAV_PARAM_TYPE_REAL32))
    saved_before = blimp.stats().params_saved
    blimp.step(1.5)  # saving waits until the changes settle (1 s)
    assert blimp.stats().params_saved == saved_before + 1
    blimp.recv()
    blimp.boot(erase=False)
    blimp.send(mav.param_request_read_encode(1, 1, p["name"].encode(), -1).pack(mav))
    (m,) = values(blimp.recv())
    assert m.param_value == pytest.approx(new, rel=1e-6)


def test_a_burst_of_sets_is_saved_once(blimp, mav, dialect, table):
    p = _float_param(table)
    saved_before = blimp.stats().params_saved
    for k in range(20):
        value = p["default"] + (p["max"] - p["default"]) * (k + 1) / 40
        blimp.send(lb.param_set(mav, p["name"], value, dialect.MAV_PARAM_TYPE_REAL32), steps=5)
    blimp.step(1.5)
    assert blimp.stats().params_saved == saved_before + 1
