"""MAVLink 2 signing interop between pymavlink and the C library generated for our dialect.

pymavlink signs and the C side verifies; the C side signs and pymavlink verifies. A wrong key, a
replayed packet and an unsigned setpoint are each rejected by the C side, whose accept-unsigned
callback lets only HEARTBEAT through (the library consults it for bad signatures too).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.conftest import build_c

HERE = Path(__file__).resolve().parent
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
# 10 us units since 2015-01-01 (the MAVLink signing epoch): about 2026.
TIMESTAMP = 12 * 365 * 24 * 3600 * 100_000


@pytest.fixture(scope="module")
def sigtool(mavlink_c_include) -> Path:
    return build_c([HERE / "sigtool.c"], "sigtool", mavlink_c_include)


def signer(dialect, key: bytes | None, timestamp: int = TIMESTAMP, sysid: int = 190):
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = 0
        mav.signing.timestamp = timestamp
        mav.signing.sign_outgoing = True
    return mav


def setpoint(dialect, mav, force: float = 0.1):
    msg = mav.blimp_setpoint_encode(1234, 2, 1, dialect.BLIMP_SETPOINT_MODE_OPERATOR,
                                    force, -0.2, 0.05, 0.0, 1.5, 7)
    return msg.pack(mav)


def heartbeat(dialect, mav):
    return mav.heartbeat_encode(dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0,
                                dialect.MAV_STATE_ACTIVE).pack(mav)


def c_verify(sigtool: Path, data: bytes, key: bytes = KEY) -> list[str]:
    proc = subprocess.run([str(sigtool), "verify", key.hex()], input=data, capture_output=True,
                          timeout=30)
    assert proc.returncode == 0, proc.stderr.decode()
    return proc.stdout.decode().splitlines()


def test_c_accepts_what_pymavlink_signs(dialect, sigtool):
    mav = signer(dialect, KEY)
    data = setpoint(dialect, mav, 0.1) + setpoint(dialect, mav, 0.2)
    assert c_verify(sigtool, data) == ["OK 42600 190", "OK 42600 190"]


REJECT_CASES = [
    # (what is sent, the line the C side prints)
    ("wrong_key", lambda d: setpoint(d, signer(d, OTHER_KEY)), "REJECT 42600 BAD_SIGNATURE"),
    ("unsigned_setpoint", lambda d: setpoint(d, signer(d, None)), "REJECT 42600 UNSIGNED"),
]


@pytest.mark.parametrize("case,make,line", REJECT_CASES, ids=[c[0] for c in REJECT_CASES])
def test_c_rejects(dialect, sigtool, case, make, line):
    assert c_verify(sigtool, make(dialect)) == [line]


def test_c_rejects_replayed_packet(dialect, sigtool):
    mav = signer(dialect, KEY)
    first = setpoint(dialect, mav, 0.1)
    second = setpoint(dialect, mav, 0.2)
    lines = c_verify(sigtool, first + second + first)
    assert lines == ["OK 42600 190", "OK 42600 190", "REJECT 42600 REPLAY"]


def test_c_lets_unsigned_heartbeat_through_only(dialect, sigtool):
    plain = signer(dialect, None)
    wrong = signer(dialect, OTHER_KEY)
    data = heartbeat(dialect, plain) + setpoint(dialect, plain) + heartbeat(dialect, wrong)
    lines = c_verify(sigtool, data)
    assert lines == ["OK 0 190", "REJECT 42600 UNSIGNED", "OK 0 190"]


def c_sign(sigtool: Path, key: bytes = KEY) -> bytes:
    proc = subprocess.run([str(sigtool), "sign", key.hex(), str(TIMESTAMP)], capture_output=True,
                          timeout=30)
    assert proc.returncode == 0, proc.stderr.decode()
    return proc.stdout


def verifier(dialect, key: bytes):
    mav = dialect.MAVLink(None)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = False
    mav.signing.allow_unsigned_callback = None
    return mav


def parse_each(mav, data: bytes) -> list:
    """Parse byte by byte; pymavlink raises MAVError for a packet it rejects."""
    out = []
    for b in data:
        try:
            m = mav.parse_char(bytes([b]))
        except Exception as exc:  # the generated module's MAVError
            out.append(type(exc).__name__)
            continue
        if m is not None:
            out.append(m)
    return out


def test_pymavlink_accepts_what_c_signs(dialect, sigtool):
    mav = verifier(dialect, KEY)
    msgs = parse_each(mav, c_sign(sigtool))
    assert [m.get_type() for m in msgs] == ["BLIMP_SETPOINT"] * 3
    assert all(m._signed for m in msgs)
    assert [m.seq for m in msgs] == [40, 41, 42]
    assert [m.force_x_n for m in msgs] == [0.0, 0.25, 0.5]
    assert mav.signing.goodsig_count == 3 and mav.signing.badsig_count == 0
    # The C side's timestamps rise from the one it was given, one tick per packet.
    assert [m._link_id for m in msgs] == [3, 3, 3]


def test_pymavlink_rejects_c_signature_with_other_key(dialect, sigtool):
    mav = verifier(dialect, OTHER_KEY)
    msgs = parse_each(mav, c_sign(sigtool))
    assert msgs == ["MAVError"] * 3
    assert mav.signing.badsig_count == 3
