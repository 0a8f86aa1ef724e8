"""Firmware parameters (firmware/modules/params.c, firmware/gen_params.py; issue 3 "Parameters"):
the generator's refusals, checked writes, and persistence in HAL storage across a simulated reboot,
with defaults restored from a corrupt block or one written by a firmware with another table.
The real C code runs through ctypes on build/firmware/host/libblimpfw.so.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
import tomllib
import zlib
from pathlib import Path

import pytest

from tests.firmware import linkbus as lb

REPO = Path(__file__).resolve().parents[2]
GEN = REPO / "firmware" / "gen_params.py"
TOML = REPO / "firmware" / "params.toml"
GEN_DIR = REPO / "build" / "firmware" / "gen"
LOAD_OK, LOAD_EMPTY, LOAD_CORRUPT, LOAD_MISMATCH, LOAD_PARTIAL = range(5)
SET_OK, SET_UNKNOWN, SET_NOT_FINITE, SET_RANGE, SET_NOT_INTEGER = range(5)
MAGIC, LAYOUT = 0x4D525042, 1


@pytest.fixture
def blimp(fwlib, dialect):
    return lb.Blimp(lb.bind(fwlib), dialect).boot()


def table() -> list[dict]:
    return json.loads((GEN_DIR / "params.json").read_text())["params"]


def toml_params() -> list[dict]:
    with TOML.open("rb") as f:
        return tomllib.load(f)["param"]


def pick(ptype: str) -> dict:
    """A parameter of that type whose range leaves room on both sides of the default."""
    for p in table():
        if p["type"] == ptype and p["min"] < p["default"] < p["max"]:
            return p
    for p in table():
        if p["type"] == ptype and p["min"] < p["max"]:
            return p
    pytest.skip(f"no {ptype} parameter with a range")


# ---- the generator ----

GOOD = {
    "name": "GOOD_ONE",
    "type": "float",
    "default": 1.0,
    "min": 0.0,
    "max": 2.0,
    "unit": "m",
    "description": "A fine parameter.",
}


def toml_entry(entry: dict) -> str:
    lines = ["[[param]]"]
    for key, value in entry.items():
        lines.append(f"{key} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"


GEN_REFUSALS = [
    # (case, entries, text the message must contain)
    # a name of 17 characters: MAVLink's param_id holds 16
    ("name_over_16", [dict(GOOD, name="ABCDEFGHIJKLMNOPQ")], "ABCDEFGHIJKLMNOPQ"),
    # the same name twice
    ("duplicate", [GOOD, dict(GOOD)], "duplicate"),
    # a key the format does not know
    ("unknown_key", [dict(GOOD, scale=2.0)], "unknown key"),
    # a type the firmware does not know
    ("unknown_type", [dict(GOOD, type="double")], "unknown type"),
    # default above max
    ("default_above_max", [dict(GOOD, default=3.0)], "outside"),
    # default below min
    ("default_below_min", [dict(GOOD, default=-1.0)], "outside"),
    # an integer parameter with a fractional default
    ("int_fraction", [dict(GOOD, type="int32", default=1.5, min=0, max=2)], "integer"),
    # a uint8 whose range does not fit 0..255
    ("uint8_range", [dict(GOOD, type="uint8", default=1, min=0, max=300)], "does not fit"),
    # min above max
    ("min_above_max", [dict(GOOD, min=3.0, max=2.0, default=2.5)], "above max"),
    # a missing field
    ("missing_unit", [{k: v for k, v in GOOD.items() if k != "unit"}], "missing"),
    # lower-case name
    ("lower_case", [dict(GOOD, name="good_one")], "upper case"),
]


@pytest.mark.parametrize("case,entries,needle", GEN_REFUSALS, ids=[c[0] for c in GEN_REFUSALS])
def test_generator_refuses(tmp_path, case, entries, needle):
    src = tmp_path / "bad_params.toml"
    src.write_text("".join(toml_entry(e) for e in entries))
    proc = subprocess.run(
        [sys.executable, str(GEN), str(src), str(tmp_path / "out")], capture_output=True, text=True
    )
    assert proc.returncode != 0
    assert str(src) in proc.stderr and needle in proc.stderr
    assert entries[-1]["name"] in proc.stderr
    assert not (tmp_path / "out" / "params_table.h").exists()


def test_generator_output_matches_the_toml_and_the_firmware(blimp):
    entries = toml_params()
    header = (GEN_DIR / "params_table.h").read_text()
    doc = json.loads((GEN_DIR / "params.json").read_text())
    assert doc["count"] == len(entries) == len(doc["params"])
    assert int(doc["table_hash"], 16) == blimp.lib.params_table_hash()
    for index, entry in enumerate(entries):
        assert f"PARAM_{entry['name']} = {index}," in header
        assert blimp.param_id(entry["name"]) == index
        assert blimp.lib.param_get(index) == pytest.approx(entry["default"], rel=1e-6, abs=1e-9)
        assert doc["params"][index]["name"] == entry["name"]


# ---- checked writes ----


def _fraction(i: dict) -> float:
    return i["default"] + 0.5 if i["default"] + 0.5 <= i["max"] else i["default"] - 0.5


REFUSALS = [
    # (case, parameter type, value from the parameter's definition, expected result)
    ("nan", "float", lambda p: math.nan, SET_NOT_FINITE),  # NaN never applies
    ("plus_inf", "float", lambda p: math.inf, SET_NOT_FINITE),  # nor +Inf
    ("minus_inf", "float", lambda p: -math.inf, SET_NOT_FINITE),  # nor -Inf
    ("below_min", "float", lambda p: p["min"] - abs(p["min"]) * 0.5 - 1.0, SET_RANGE),
    ("above_max", "float", lambda p: p["max"] + abs(p["max"]) * 0.5 + 1.0, SET_RANGE),
    ("int_fraction", "int32", _fraction, SET_NOT_INTEGER),  # 100.5 for an integer
    ("int_above_max", "int32", lambda p: p["max"] + 1, SET_RANGE),
]


@pytest.mark.parametrize("case,ptype,value,expected", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_refused_write_leaves_value(blimp, case, ptype, value, expected):
    lib = blimp.lib
    p = pick(ptype)
    before, gen = lib.param_get(p["index"]), lib.params_generation()
    assert lib.param_try_set(p["index"], value(p)) == expected
    assert lib.param_set(p["index"], value(p)) is False
    assert lib.param_get(p["index"]) == before
    assert lib.params_generation() == gen


def test_accepted_write_changes_value_and_generation(blimp):
    lib = blimp.lib
    f, i = pick("float"), pick("int32")
    gen = lib.params_generation()
    new_f = (f["default"] + f["max"]) / 2
    assert lib.param_set(f["index"], new_f)
    assert lib.param_get(f["index"]) == pytest.approx(new_f, rel=1e-6)
    assert lib.params_generation() == gen + 1
    new_i = int(i["default"]) + 1 if i["default"] + 1 <= i["max"] else int(i["default"]) - 1
    assert lib.param_set(i["index"], float(new_i))
    assert lib.param_get_i(i["index"]) == new_i
    assert lib.params_generation() == gen + 2
    # the same value again is not a change
    assert lib.param_set(i["index"], float(new_i))
    assert lib.params_generation() == gen + 2


def test_unknown_id_and_name(blimp):
    lib = blimp.lib
    n = len(table())
    assert lib.param_try_set(n, 1.0) == SET_UNKNOWN
    assert math.isnan(lib.param_get(n))
    assert lib.param_find(b"NO_SUCH_PARAM") == -1
    # a name padded with NULs (as in a MAVLink param_id) is found
    assert lib.param_find(b"SYSID\0\0\0\0\0\0\0\0\0\0\0") == blimp.param_id("SYSID") >= 0


# ---- persistence ----


def raw_block(lib) -> bytes:
    buf = bytes(2048)
    n = lib.host_storage_raw(lb.SLOT_PARAMS, buf, len(buf))
    return buf[:n]


def make_block(values_bits: list[int], table_hash: int, count: int | None = None) -> bytes:
    count = len(values_bits) if count is None else count
    body = struct.pack("<IHHI", MAGIC, LAYOUT, count, table_hash) + struct.pack(
        f"<{len(values_bits)}I", *values_bits
    )
    return body + struct.pack("<I", zlib.crc32(body))


def test_values_survive_a_reboot(blimp):
    lib = blimp.lib
    f, i = pick("float"), pick("int32")
    new_f = (f["default"] + f["max"]) / 2
    new_i = int(i["max"])
    assert lib.param_set(f["index"], new_f) and lib.param_set(i["index"], float(new_i))
    assert lib.params_save()
    block = raw_block(lib)
    # the block's CRC is a standard CRC-32 (what the ground station or a tool can check)
    assert struct.unpack("<I", block[-4:])[0] == zlib.crc32(block[:-4])
    blimp.boot(erase=False)
    assert lib.params_load_result() == LOAD_OK
    assert lib.param_get(f["index"]) == pytest.approx(new_f, rel=1e-6)
    assert lib.param_get_i(i["index"]) == new_i
    assert lb.texts(blimp.recv()) == []  # nothing to report


def test_first_boot_has_defaults(blimp):
    assert blimp.lib.params_load_result() == LOAD_EMPTY
    assert all(
        blimp.lib.param_get(p["index"]) == pytest.approx(p["default"], rel=1e-6, abs=1e-9)
        for p in table()
    )


CORRUPTIONS = [
    # (case, byte offset into the block (negative: from its end), xor mask)
    ("magic", 0, 0x01),  # not our block at all
    ("layout_version", 4, 0x02),  # another layout
    ("count", 6, 0x01),  # count no longer matches the CRC's position
    ("value_bit", 12, 0x10),  # a flipped bit in the first value
    ("last_value", -5, 0x80),  # a flipped bit in the last value
    ("crc", -1, 0xFF),  # the CRC itself
]


@pytest.mark.parametrize("case,offset,mask", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_corrupt_store_restores_defaults(blimp, case, offset, mask):
    lib = blimp.lib
    f = pick("float")
    assert lib.param_set(f["index"], f["max"]) and lib.params_save()
    size = len(raw_block(lib))
    lib.host_storage_corrupt(lb.SLOT_PARAMS, offset % size, mask)
    blimp.boot(erase=False)
    assert lib.params_load_result() == LOAD_CORRUPT
    assert lib.param_get(f["index"]) == pytest.approx(f["default"], rel=1e-6, abs=1e-9)
    assert any("corrupt" in t and "defaults" in t for t in lb.texts(blimp.recv()))


def test_table_hash_mismatch_restores_defaults(blimp):
    """A block from a firmware with another table (valid CRC, other hash) is not read."""
    lib = blimp.lib
    f = pick("float")
    assert lib.param_set(f["index"], f["max"]) and lib.params_save()
    block = raw_block(lib)
    values = list(struct.unpack(f"<{(len(block) - 16) // 4}I", block[12:-4]))
    forged = make_block(values, lib.params_table_hash() ^ 0x1)
    assert lib.hal_storage_save(lb.SLOT_PARAMS, forged, len(forged))
    blimp.boot(erase=False)
    assert lib.params_load_result() == LOAD_MISMATCH
    assert lib.param_get(f["index"]) == pytest.approx(f["default"], rel=1e-6, abs=1e-9)
    assert any("differs" in t for t in lb.texts(blimp.recv()))


def test_stored_value_out_of_range_is_defaulted_alone(blimp):
    """Same table, but one stored value outside today's limits: that one defaults, others stay."""
    lib = blimp.lib
    f, i = pick("float"), pick("int32")
    assert lib.param_set(i["index"], float(i["max"])) and lib.params_save()
    block = raw_block(lib)
    values = list(struct.unpack(f"<{(len(block) - 16) // 4}I", block[12:-4]))
    values[f["index"]] = struct.unpack("<I", struct.pack("<f", f["max"] * 2 + 1))[0]
    forged = make_block(values, lib.params_table_hash())
    assert lib.hal_storage_save(lb.SLOT_PARAMS, forged, len(forged))
    blimp.boot(erase=False)
    assert lib.params_load_result() == LOAD_PARTIAL
    assert lib.param_get(f["index"]) == pytest.approx(f["default"], rel=1e-6, abs=1e-9)
    assert lib.param_get_i(i["index"]) == int(i["max"])


def test_failed_save_keeps_previous_block(blimp):
    lib = blimp.lib
    f = pick("float")
    assert lib.params_save()
    before = raw_block(lib)
    lib.host_storage_fail_writes(True)
    try:
        assert lib.param_set(f["index"], f["max"])
        assert lib.params_save() is False
        assert raw_block(lib) == before
    finally:
        lib.host_storage_fail_writes(False)
