"""Connect-time compatibility check, firmware side (issue 10; docs/dialect.md "Compatibility"): the
blimp reports its firmware version and the checksum of the dialect it was built with (first 8 bytes
of blimp.xml's SHA-256) in AUTOPILOT_VERSION; `mavlink_dialect.dialect_mismatch()` is what the
ground station uses to refuse a blimp built from another dialect. pymavlink is the ground station.
"""

from __future__ import annotations

import hashlib

import pytest

import mavlink_dialect
from tests.firmware import linkbus as lb


def autopilot_version(fwlib, dialect, key: bytes | None = None):
    """Boot a blimp (keyed over the wire when key is given), ask for AUTOPILOT_VERSION as a ground
    station does at connect time, and return the one that came back."""
    blimp = lb.Blimp(lb.bind(fwlib), dialect).boot()
    if key is not None:
        blimp.send(lb.setup_signing(lb.gcs(dialect), key, lb.TS_2026), port=lb.WIRED, steps=2)
        blimp.rx_key = key
    blimp.step(0.2)
    blimp.recv(), blimp.take(lb.WIRED)
    gs = lb.gcs(dialect, key, timestamp=lb.TS_2026 + 10**6)
    blimp.send(lb.command(dialect, gs, dialect.MAV_CMD_REQUEST_MESSAGE,
                          float(dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION)), steps=2)
    versions = lb.of_type(blimp.recv(), "AUTOPILOT_VERSION")
    assert len(versions) == 1
    return versions[0]


@pytest.mark.parametrize("keyed", [False, True], ids=["open_link", "keyed_link"])
def test_autopilot_version_carries_the_dialect_checksum(fwlib, dialect, keyed):
    # the firmware was built from this checkout, so it reports exactly this blimp.xml's checksum
    v = autopilot_version(fwlib, dialect, lb.KEY if keyed else None)
    reported = bytes(v.flight_custom_version)
    # ASCII (QGroundControl shows this field as text): the checksum's first 8 hex digits
    expected = hashlib.sha256(mavlink_dialect.XML_PATH.read_bytes()).hexdigest()[:8].encode()
    assert reported == expected == mavlink_dialect.dialect_checksum()
    assert reported.decode("ascii").isalnum()
    assert mavlink_dialect.dialect_mismatch(v.flight_custom_version, v.get_srcSystem()) is None
    # the firmware version: 0.1.0 (major << 24 | minor << 16 | patch << 8 | type), never 0
    assert v.flight_sw_version == 0x00010000


def test_checksum_matches_the_stamp_of_the_generated_code():
    # the firmware's header is generated from build/mavlink/xml.sha256: both name the same file
    stamp = (mavlink_dialect.build_dir() / "xml.sha256").read_text().strip()
    assert stamp[:8].encode() == mavlink_dialect.dialect_checksum()


MISMATCHES = [
    # (case, what the blimp reports)
    ("another_dialect", bytes.fromhex("0123456789abcdef")),
    ("one_bit_off", None),  # our checksum with its last bit flipped
    ("no_checksum", bytes(8)),  # a firmware from before the check, or another autopilot
    ("short", b"\x01\x02"),
]


@pytest.mark.parametrize("case,reported", MISMATCHES, ids=[m[0] for m in MISMATCHES])
def test_another_dialect_is_refused_with_what_to_flash(case, reported):
    if reported is None:
        ours = mavlink_dialect.dialect_checksum()
        reported = ours[:-1] + bytes([ours[-1] ^ 1])
    text = mavlink_dialect.dialect_mismatch(list(reported), sysid=3)
    assert text is not None
    assert text.startswith("blimp 3 was built with")
    assert mavlink_dialect.dialect_checksum().decode() in text
    assert "make firmware" in text and "blimp-flash write" in text
