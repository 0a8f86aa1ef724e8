"""blimp.xml itself: ids in our block, every field described, every physical field with a unit,
generation reproducible, and the generated testsuite.h compiling warning-free and running clean."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import mavlink_dialect
from tests.conftest import build_c
from tests.dialect.test_roundtrip import custom_messages

HERE = Path(__file__).resolve().parent
# MAVLink's schema list of units, plus the SI units our forces and torques need.
EXTRA_UNITS = {"N", "N.m"}
# Fields that carry a count, an id, a bitmask, an enum or a sequence number: no unit.
DIMENSIONLESS_TYPES = {"uint8_t", "uint16_t", "int8_t", "char"}


def schema_units() -> set[str]:
    from lxml import etree
    from pymavlink.generator import mavgen

    tree = etree.parse(mavgen.schemaFile)
    ns = {"xs": "http://www.w3.org/2001/XMLSchema"}
    return {e.get("value") for e in tree.iterfind(".//xs:simpleType[@name='SI_Unit']//"
                                                     "xs:enumeration", ns)}


def test_message_ids_are_in_our_block():
    for m in custom_messages():
        if m.id in mavlink_dialect.UPSTREAM_COPIES:
            continue
        assert m.id in mavlink_dialect.ID_BLOCK, f"{m.name} id {m.id} outside our block"


def test_upstream_copies_keep_their_upstream_crc_extra():
    """PROTOCOL_VERSION, AVAILABLE_MODES, CURRENT_MODE: copies of upstream MAVLink, so their frames
    must be QGroundControl's (same id, same name, same CRC extra)."""
    got = {m.id: (m.name, m.crc_extra) for m in custom_messages()
           if m.id in mavlink_dialect.UPSTREAM_COPIES}
    assert got == mavlink_dialect.UPSTREAM_COPIES


def test_every_field_has_a_description_and_units_where_physical():
    units = schema_units() | EXTRA_UNITS
    assert "m/s" in units  # the schema was read
    for m in custom_messages():
        if m.id in mavlink_dialect.UPSTREAM_COPIES:
            continue  # upstream's text, copied as it is
        assert m.description.strip(), m.name
        for f in m.fields:
            unit = f.units.strip("[]")  # mavparse keeps units as "[ms]"
            where = f"{m.name}.{f.name}"
            assert len(f.description.strip()) >= 10, f"{where} has no description"
            if unit:
                assert unit in units, f"{where}: unknown unit {unit!r}"
            elif f.type in ("float", "double"):
                # A float without a unit must say it is normalised.
                assert "in [-1, 1]" in f.description, f"{where} is a {f.type} without units"
            elif not unit and not f.enum and f.type not in DIMENSIONLESS_TYPES:
                pytest.fail(f"{where} ({f.type}) has neither units nor enum")


def test_generation_is_reproducible(tmp_path, monkeypatch):
    first = mavlink_dialect.python_module_path().read_text()
    monkeypatch.setenv("BLIMP_BUILD_DIR", str(tmp_path))
    mavlink_dialect.generate(force=True)
    assert (tmp_path / "mavlink" / "python" / "blimp.py").read_text() == first
    assert (tmp_path / "mavlink" / "c" / "blimp" / "mavlink.h").exists()


def test_generated_testsuite_compiles_clean_and_passes(mavlink_c_include):
    exe = build_c([HERE / "testsuite_main.c"], "dialect_testsuite", mavlink_c_include,
                  extra_flags=["-Wno-address-of-packed-member"])
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 assertion failures" in proc.stdout
