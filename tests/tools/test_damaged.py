"""Damaged, truncated and foreign files (issue 9): the reader reports every record before the
damage and says where it is (exit 1), refuses files that are not tlogs (exit 2), counts frames of
other dialects by id and frames with a bad CRC, reads common.xml logs, and keeps its memory bounded
whatever the file's length."""

from __future__ import annotations

import json
import os
import random
import struct
import tracemalloc

import pytest

from tests.tools.conftest import run_cli
from tools.blimp_log.reader import LOST_SYNC, NOT_A_TLOG, TRUNCATED, TlogReader

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega, common  # noqa: E402


def offsets(frames) -> list[int]:
    """Byte offset of each record (8-byte timestamp + frame) in the written file."""
    out, pos = [], 0
    for _, frame in frames:
        out.append(pos)
        pos += 8 + len(frame)
    return out + [pos]


def summarize(path) -> tuple[int, dict, str]:
    res = run_cli("summary", "--json", path)
    return res.rc, (json.loads(res.out) if res.out else {}), res.err


K = 300   # the record at which the file is cut or damaged

CUTS = [
    # (case, cut position relative to record K's start, records read, damage)
    ("at_a_record_boundary", 0, K, None),                 # a shorter but whole log
    ("inside_a_timestamp", 3, K, TRUNCATED),
    ("after_the_timestamp", 8, K, TRUNCATED),             # the frame is missing entirely
    ("inside_the_frame_header", 8 + 4, K, TRUNCATED),
    ("one_byte_short", "end-1", K, TRUNCATED),             # the last byte of the CRC is gone
]


@pytest.mark.parametrize("case,cut,n,damage", CUTS, ids=[c[0] for c in CUTS])
def test_truncated_file_reports_everything_before(host_flight, decoded, tmp_path, case, cut, n,
                                                  damage):
    offs = offsets(host_flight.frames)
    at = offs[K + 1] - 1 if cut == "end-1" else offs[K] + cut
    path = tmp_path / "cut.tlog"
    path.write_bytes(host_flight.path.read_bytes()[:at])
    rc, summ, err = summarize(path)
    assert summ["file"]["records"] == n
    assert summ["file"]["damage"] == damage
    # the counts are those of the first n records
    assert sum(s["messages"] for s in summ["systems"]) == n
    assert summ["duration_s"] == pytest.approx((decoded[n - 1].t_us - decoded[0].t_us) / 1e6)
    if damage is None:
        assert rc == 0 and err == ""
    else:
        assert rc == 1
        assert summ["file"]["damage_offset"] == offs[K]
        assert f"truncated at byte {offs[K]} of {at}" in err
        assert f"{n} records before it were read" in err


def test_garbage_in_the_middle_stops_there(host_flight, tmp_path):
    data = host_flight.path.read_bytes()
    offs = offsets(host_flight.frames)
    for name, junk in [("zeros", bytes(20)),
                       # a plausible timestamp, then no MAVLink frame
                       ("text_after_timestamp", struct.pack(">Q", host_flight.frames[K][0])
                        + b"hello, not a frame")]:
        path = tmp_path / f"{name}.tlog"
        path.write_bytes(data[:offs[K]] + junk + data[offs[K]:])
        rc, summ, err = summarize(path)
        assert rc == 1, name
        assert (summ["file"]["records"], summ["file"]["damage"]) == (K, LOST_SYNC)
        assert f"damaged at byte {offs[K]}" in err


FOREIGN = [
    # (case, file content)
    ("random_bytes", random.Random(7).randbytes(4096)),
    ("png_image", b"\x89PNG\r\n\x1a\n" + bytes(200)),
    ("csv_text", b"# blimp-sitl ground truth\npose,2500,1,7.5,4.0,-1.2\n" * 20),
    ("shorter_than_a_record", b"\x00\x05\xe3"),
    # MAVLink frames without the tlog timestamps (a raw serial capture)
    ("raw_mavlink_stream", b"".join(
        common.MAVLink(None, 1, 1).heartbeat_encode(2, 3, 0, 0, 4).pack(common.MAVLink(None, 1, 1))
        for _ in range(10))),
]


@pytest.mark.parametrize("case,content", FOREIGN, ids=[f[0] for f in FOREIGN])
def test_foreign_file_is_not_a_tlog(tmp_path, case, content):
    path = tmp_path / "foreign.tlog"
    path.write_bytes(content)
    for verb in (["summary"], ["dump"], ["plot", "-o", str(tmp_path / "plots")]):
        res = run_cli(verb[0], path, *verb[1:])
        assert res.rc == 2, verb
        assert "not a tlog" in res.err
        assert res.out == ""


def test_empty_file_is_an_empty_log(tmp_path):
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    rc, summ, err = summarize(path)
    assert (rc, summ["file"]["records"], summ["systems"], summ["file"]["damage"]) == (
        0, 0, [], None)


def frames_of(module, sysid: int, build) -> list[bytes]:
    mav = module.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return [m.pack(mav) for m in build(mav)]


def write_tlog(path, frames, t0_us=1_767_225_600_000_000, dt_us=100_000):
    with open(path, "wb") as f:
        for k, frame in enumerate(frames):
            f.write(struct.pack(">Q", t0_us + k * dt_us) + frame)


def test_other_dialect_ids_are_counted_not_fatal(host_flight, tmp_path):
    # AHRS2 (id 178) is ArduPilot's, not in common.xml nor ours
    apm = frames_of(ardupilotmega, 7, lambda mav: [
        mav.ahrs2_encode(0.1, 0.2, 0.3, 10.0, 0, 0) for _ in range(5)])
    ours = [frame for _, frame in host_flight.frames[:50]]
    path = tmp_path / "mixed.tlog"
    write_tlog(path, ours[:25] + apm + ours[25:])
    rc, summ, _ = summarize(path)
    assert rc == 0
    assert summ["file"]["unknown_ids"] == {"178": 5}
    assert summ["file"]["records"] == 55
    assert sum(s["messages"] for s in summ["systems"]) == 50      # unknown: not attributed


def test_bad_crc_frame_is_counted_and_skipped(host_flight, tmp_path):
    offs = offsets(host_flight.frames)
    data = bytearray(host_flight.path.read_bytes())
    data[offs[K + 1] - 1] ^= 0xFF                                  # record K's last CRC byte
    path = tmp_path / "crc.tlog"
    path.write_bytes(bytes(data))
    rc, summ, _ = summarize(path)
    assert rc == 0
    assert summ["file"]["bad_frames"] == 1
    assert summ["file"]["records"] == len(host_flight.frames) - 1


def test_common_dialect_log_is_read(tmp_path):
    frames = frames_of(common, 42, lambda mav: [
        mav.heartbeat_encode(common.MAV_TYPE_QUADROTOR, common.MAV_AUTOPILOT_PX4, 0, 0, 4),
        mav.global_position_int_encode(1000, 473977420, 85455940, 500000, 10000, 0, 0, 0, 0),
        mav.statustext_encode(common.MAV_SEVERITY_WARNING, b"battery low"),
    ] * 4)
    path = tmp_path / "px4.tlog"
    write_tlog(path, frames)
    rc, summ, _ = summarize(path)
    assert rc == 0
    (sy,) = summ["systems"]
    assert sy["components"] == {"1": {"type": "MAV_TYPE_QUADROTOR",
                                      "autopilot": "MAV_AUTOPILOT_PX4"}}
    assert sy["counts"] == {"GLOBAL_POSITION_INT": 4, "HEARTBEAT": 4, "STATUSTEXT": 4}
    # a warning of another vehicle is an alert
    assert [a["detail"] for a in summ["alerts"]] == ["battery low"] * 4


def peak_bytes(path, dialect) -> int:
    tracemalloc.start()
    n = sum(1 for _ in TlogReader(path, dialect, chunk_bytes=8 << 10))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n > 0
    return peak


def test_memory_does_not_grow_with_the_file(host_flight, dialect, tmp_path):
    data = host_flight.path.read_bytes()
    small, big = tmp_path / "x1.tlog", tmp_path / "x8.tlog"
    small.write_bytes(data)
    big.write_bytes(data * 8)           # 8 times longer, many more chunks
    assert peak_bytes(big, dialect) < 1.5 * peak_bytes(small, dialect)


def test_progress_is_shown_on_stderr(host_flight):
    res = run_cli("summary", "--progress", host_flight.path)
    assert res.rc == 0
    size_mb = host_flight.path.stat().st_size / 1e6
    assert f"100.0% ({size_mb:.1f} of {size_mb:.1f} MB)" in res.err
    assert "%" not in run_cli("summary", "-q", "--progress", host_flight.path).err


def test_reader_report_names_the_damage(host_flight, dialect, tmp_path):
    path = tmp_path / "short.tlog"
    path.write_bytes(host_flight.path.read_bytes()[:-5])
    reader = TlogReader(path, dialect)
    n = sum(1 for _ in reader)
    rep = reader.report
    assert (n, rep.records, rep.damage) == (len(host_flight.frames) - 1,
                                           len(host_flight.frames) - 1, TRUNCATED)
    last = host_flight.frames[-1][1]
    assert f"partial MAVLink frame: {len(last) - 5} of {len(last)} bytes" in rep.damage_text()
    assert NOT_A_TLOG not in rep.damage_text()


FRAMINGS = [
    # (case, how the frames were packed)
    ("mavlink1", lambda msg, mav: msg.pack(mav, force_mavlink1=True)),   # 0xFE frames
    ("signed", None),                   # MAVLink 2 signed: read without the key, not verified
]


@pytest.mark.parametrize("case,pack", FRAMINGS, ids=[f[0] for f in FRAMINGS])
def test_other_framings_are_read(tmp_path, dialect, case, pack):
    mav = dialect.MAVLink(None, srcSystem=9, srcComponent=1)
    if pack is None:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.timestamp = 1
        mav.signing.sign_outgoing = True
        pack = lambda msg, m: msg.pack(m)  # noqa: E731
    msgs = [mav.heartbeat_encode(dialect.MAV_TYPE_AIRSHIP, dialect.MAV_AUTOPILOT_GENERIC, 0, 0, 4),
            mav.statustext_encode(dialect.MAV_SEVERITY_NOTICE, b"hello")] * 3
    frames = [pack(m, mav) for m in msgs]
    assert {f[0] for f in frames} == ({0xFE} if case == "mavlink1" else {0xFD})
    path = tmp_path / f"{case}.tlog"
    write_tlog(path, frames)
    rc, summ, _ = summarize(path)
    assert rc == 0
    (sy,) = summ["systems"]
    assert (sy["sysid"], sy["counts"]) == (9, {"HEARTBEAT": 3, "STATUSTEXT": 3})
