"""The ground station never loses log data (issue 10): a child process runs the real
GroundStation and SessionLog flying a simulated blimp (real firmware, lockstep); it is killed
with SIGKILL mid-flight. Everything in session.tlog must then be whole records that pymavlink
reads back, and a torn tail (a record cut short) must not be read as a message.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

import mavlink_dialect

from .conftest import needs_firmware

pytestmark = needs_firmware

ROOT = Path(__file__).resolve().parents[2]
CHILD = """
import sys
from sitl.world import World
from tests.reliability.conftest import lockstep_gs
with World(2, seed=1, scenario="line", cameras=False, radio="ideal") as world:
    session, _ = lockstep_gs(world, 2, log_dir=sys.argv[1])
    gs = session.gs
    logged = [0]
    write = gs.log.packet
    def packet(data, unix_s=None):
        write(data, unix_s)
        logged[0] += 1         # counted once SessionLog.packet has returned
    gs.log.packet = packet      # every record, sent, received or estimated, goes through it
    while True:
        session.run(0.2)
        print(logged[0], flush=True)
"""
KILL_AFTER_RECORDS = 1500    # a few seconds of flight: well past a buffered writer's 8 KiB


def records(data: bytes) -> tuple[int, int]:
    """(whole records, offset where they end): 8-byte stamp + one MAVLink 2 frame each."""
    n = off = 0
    while off + 8 + 10 <= len(data):
        frame = data[off + 8:]
        if frame[0] != 0xFD:
            break
        size = 12 + frame[1] + (13 if frame[2] & 1 else 0)
        if off + 8 + size > len(data):
            break
        n, off = n + 1, off + 8 + size
    return n, off


def read_back(path: Path) -> list:
    """Every message pymavlink's tlog reader returns, parsed with our dialect."""
    conn = mavutil.mavlink_connection(str(path))
    conn.mav = mavlink_dialect.load().MAVLink(conn)
    conn.mav.robust_parsing = True
    out = []
    while (msg := conn.recv_msg()) is not None:
        out.append(msg)
    conn.close()
    return out


@pytest.fixture(scope="module")
def killed_log(tmp_path_factory) -> tuple[Path, int]:
    """(session.tlog, records the child had logged when it was killed)."""
    folder = tmp_path_factory.mktemp("gs")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(folder)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True)
    logged = 0
    try:
        while logged < KILL_AFTER_RECORDS:
            line = proc.stdout.readline()
            assert line, "the ground station child died on its own"
            logged = int(line)
        os.kill(proc.pid, signal.SIGKILL)           # mid-flight: the loop never stops itself
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return folder / "session.tlog", logged


def test_kill_9_leaves_only_whole_records(killed_log):
    tlog, logged = killed_log
    data = tlog.read_bytes()
    n, end = records(data)
    assert end == len(data), f"{len(data) - end} bytes of a torn record at the end"
    # nothing lost: every record the ground station had logged before the kill is on disk
    assert n >= logged >= KILL_AFTER_RECORDS
    msgs = read_back(tlog)
    assert len(msgs) == n
    kinds = {m.get_type() for m in msgs}
    assert "BAD_DATA" not in kinds
    # both directions were logged: the blimps' telemetry and what the ground station sent
    assert {"HEARTBEAT", "BLIMP_STATE", "BLIMP_SETPOINT", "AUTOPILOT_VERSION"} <= kinds
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)


CUTS = [
    # (case, bytes cut off the end of the last record)
    ("stamp_only", None),       # the 8-byte stamp written, its frame not
    ("half_frame", 0.5),        # the frame cut in the middle (its CRC is missing or wrong)
    ("last_byte", 1),           # everything but the CRC's last byte
]


@pytest.mark.parametrize("case,cut", CUTS, ids=[c[0] for c in CUTS])
def test_a_torn_last_record_is_not_read_as_a_message(killed_log, tmp_path, case, cut):
    tlog, _ = killed_log
    data = tlog.read_bytes()
    n, _ = records(data)
    _, last_start = records(data[:len(data) - 1])      # offset of the last record
    frame_len = len(data) - last_start - 8
    if cut is None:
        torn = data[:last_start + 8]
    elif isinstance(cut, float):
        torn = data[:last_start + 8 + int(frame_len * cut)]
    else:
        torn = data[:len(data) - cut]
    path = tmp_path / "torn.tlog"
    path.write_bytes(torn)
    msgs = read_back(path)
    assert [m.get_type() for m in msgs] == [m.get_type() for m in read_back(tlog)][:n - 1]
