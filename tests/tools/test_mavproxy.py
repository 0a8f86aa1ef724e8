"""MAVProxy against a `blimp-sitl run` blimp (issue 9): it connects over UDP, sees the HEARTBEAT
of an airship, fetches every parameter, shows and sets one, and arms the blimp. The effects are
then checked by our own pymavlink client on the same endpoint, and MAVProxy's own tlog is read by
`blimp-log summary`."""

from __future__ import annotations

import json
import re
import socket
import time

import pytest

from tests.tools import mavproxy, sitlflight
from tests.tools.conftest import run_cli
from tools.blimp_log import pymavlink_shim


def ask_blimp(dialect, port: int, seconds: float = 5.0):
    """Our own client: PARAM_REQUEST_READ TEL_SYS_HZ; the reply (value, parameter count) and the
    latest BLIMP_STATE."""
    mav = dialect.MAVLink(None, srcSystem=254, srcComponent=190)
    parser = dialect.MAVLink(None)
    value = count = state = None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(0.2)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and (value is None or state is None):
            s.sendto(mav.param_request_read_encode(1, 1, b"TEL_SYS_HZ", -1).pack(mav),
                     ("127.0.0.1", port))
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == "TEL_SYS_HZ":
                    value, count = m.param_value, m.param_count
                elif m.get_type() == "BLIMP_STATE":
                    state = m
    return value, count, state


@pytest.fixture(scope="module")
def mavproxy_venv():
    try:
        return mavproxy.ensure_venv()
    except mavproxy.MavproxyUnavailable as e:
        pytest.skip(f"MAVProxy could not be installed (package index unreachable?): {e}")


def test_mavproxy_flies_a_sitl_blimp(mavproxy_venv, dialect, tmp_path):
    sitlflight.build_firmware()
    shim = pymavlink_shim.write(tmp_path / "shim")
    sitl = sitlflight.Sitl(tmp_path, blimps=1, duration_s=300.0, truth=False)
    port = sitl.port(1)
    try:
        old, count, _ = ask_blimp(dialect, port)
    except BaseException:
        sitl.stop()
        raise
    assert old is not None, "the SITL blimp did not answer"
    log = tmp_path / "mavproxy.tlog"
    # our mode names for pymavlink (MAVProxy's HOME is tmp_path): custom_mode -> HOLD, OPERATOR, ...
    pymavlink_shim.write_mode_map(tmp_path)
    mp = mavproxy.Mavproxy(f"udpout:127.0.0.1:{port}", shim, tmp_path, log)
    try:
        mp.expect(r"Detected vehicle 1:1")
        mp.send("set param_ftp 0")          # the firmware has no MAVLink FTP
        # the airship's heartbeat, as MAVProxy decoded it
        mp.send("status HEARTBEAT")
        hb = mp.expect(r"HEARTBEAT \{type : (\d+), autopilot : (\d+)")
        assert (int(hb[1]), int(hb[2])) == (dialect.MAV_TYPE_AIRSHIP, dialect.MAV_AUTOPILOT_GENERIC)
        # the whole parameter table
        mp.send("param fetch")
        n = int(mp.expect(r"Received (\d+) parameters")[1])
        assert n == count
        mp.send("param show TEL_SYS_HZ")
        assert float(mp.expect(r"TEL_SYS_HZ\s+(\S+)")[1]) == old
        new = old + 1.0
        mp.send(f"param set TEL_SYS_HZ {new:g}")
        mp.send("param show TEL_SYS_HZ")
        deadline = time.monotonic() + 10
        while float(mp.expect(r"TEL_SYS_HZ\s+(\S+)")[1]) != new:   # until the blimp echoed it
            assert time.monotonic() < deadline, mp.text[-2000:]
            time.sleep(0.2)
            mp.send("param show TEL_SYS_HZ")
        # arming through COMMAND_LONG
        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        mp.expect(r"ARMED")
        # modes by our names: HOLD by MAV_CMD_DO_SET_MODE, the stream modes refused
        mp.send("mode")
        listed = mp.expect(r"Available modes: +([^\n]*)\n")[1]   # the whole line
        # (MAVProxy's prompt may land on the same line)
        names = set(listed.replace(",", " ").split())
        assert {"HOLD", "OPERATOR", "FOLLOWER"} <= names and not names & {"LAND", "MANUAL"}, listed
        mp.send("mode HOLD")
        mp.expect(r"DO_SET_MODE: ACCEPTED")
        mp.send("mode OPERATOR")
        mp.expect(r"DO_SET_MODE: DENIED")
    finally:
        out = mp.close()
    try:
        value, _, state = ask_blimp(dialect, port)
    finally:
        sitl.stop()
    assert value == new, out[-2000:]
    # the mode MAVProxy announces is ours (issue 20: it said "LAND" for HOLD)
    announced = re.findall(r"Mode ([A-Z]\w*)", out)
    assert "HOLD" in announced and "LAND" not in announced, out[-2000:]
    assert state is not None and state.armed == 1
    # MAVProxy's own tlog, read by blimp-log
    res = run_cli("summary", "--json", log)
    assert res.rc == 0, res.err
    summ = json.loads(res.out)
    (blimp,) = [s for s in summ["systems"] if s["sysid"] == 1]
    assert blimp["components"]["1"]["type"] == "MAV_TYPE_AIRSHIP"
    changes = [(p["name"], p["old"], p["new"]) for p in summ["params_changed"]]
    assert ("TEL_SYS_HZ", old, new) in changes
    armed = run_cli("dump", log, "-f", "jsonl", "-t", "BLIMP_STATE", "-w", "armed==1")
    assert armed.out.strip(), "no armed BLIMP_STATE in MAVProxy's log"
    assert re.search(r"MAV_TYPE_GCS", res.out)          # MAVProxy's own heartbeats are logged
