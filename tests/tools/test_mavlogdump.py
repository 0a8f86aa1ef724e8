"""pymavlink's own mavlogdump.py reads our tlogs with our dialect (issue 9), through the
PYTHONPATH folder written by tools/blimp_log/pymavlink_shim.py (nothing written into
site-packages): its JSON output must hold every recorded message with the recorded values, and
its --condition must select what `blimp-log dump --where` selects."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.tools.conftest import run_cli
from tools.blimp_log import pymavlink_shim

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


@pytest.fixture(scope="module")
def shim(tmp_path_factory) -> Path:
    return pymavlink_shim.write(tmp_path_factory.mktemp("shim"))


def mavlogdump(shim: Path | None, *args) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if shim is not None:
        env["PYTHONPATH"] = str(shim)
    proc = subprocess.run([sys.executable, str(MAVLOGDUMP), *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc


def test_mavlogdump_json_holds_every_message(recorded, shim):
    flight, decoded = recorded
    proc = mavlogdump(shim, "--dialect", "blimp", "--format", "json", flight.path)
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [r["meta"]["type"] for r in rows] == [d.msg.get_type() for d in decoded]
    assert [r["meta"]["timestamp"] for r in rows] == pytest.approx(
        [d.t_us / 1e6 for d in decoded], abs=1e-6)
    for row, d in zip(rows, decoded, strict=True):
        if d.msg.get_type() in ("BLIMP_STATE", "BLIMP_SWARM_ROLE", "PARAM_VALUE"):
            assert row["data"] == {k: getattr(d.msg, k) for k in d.msg.get_fieldnames()}


CONDITIONS = [
    # (case, mavlogdump --types and --condition, the same as blimp-log dump arguments)
    # (mavlogdump evaluates a condition on the latest message of each type from the first vehicle
    # that sent a HEARTBEAT, here blimp 1, so only that vehicle's messages are compared)
    ("height_above", "BLIMP_STATE", "BLIMP_STATE.height_m>1.2",
     ["-t", "BLIMP_STATE", "-w", "height_m>1.2"]),
    ("failsafe_bit", "BLIMP_STATE", "BLIMP_STATE.failsafe&1",
     ["-t", "BLIMP_STATE", "-w", "failsafe&1"]),
    ("param_value_above", "PARAM_VALUE", "PARAM_VALUE.param_value>50",
     ["-t", "PARAM_VALUE", "-w", "param_value>50"]),
]


@pytest.mark.parametrize("case,types,condition,ours", CONDITIONS, ids=[c[0] for c in CONDITIONS])
def test_mavlogdump_condition_agrees_with_dump(host_flight, shim, case, types, condition, ours):
    proc = mavlogdump(shim, "--dialect", "blimp", "--format", "json", "--types", types,
                      "--condition", condition, host_flight.path)
    theirs = [round(json.loads(line)["meta"]["timestamp"] * 1e6) for line in
              proc.stdout.splitlines()]
    res = run_cli("dump", host_flight.path, "-f", "jsonl", *ours)
    mine = [json.loads(line)["t_us"] for line in res.out.splitlines()]
    assert theirs == mine
    assert mine


def test_without_our_dialect_mavlogdump_sees_no_blimp_state(host_flight):
    # control: pymavlink's default dialect (ardupilotmega) lacks our messages
    proc = mavlogdump(None, "--types", "BLIMP_STATE", host_flight.path)
    assert proc.stdout.strip() == ""
