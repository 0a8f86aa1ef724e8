"""`blimp-log dump` on the host-board flight (issue 9): each filter's output is compared with the
messages selected here by hand from the written frames (decoded one by one with pymavlink); the
three formats carry the same values; bad conditions are refused with a clear message."""

from __future__ import annotations

import csv
import io
import json

import pytest

from tests.tools.conftest import run_cli


def rel_s(decoded, d):
    return (d.t_us - decoded[0].t_us) / 1e6


FILTERS = [
    # (case, dump arguments, the same selection as a predicate over (decoded list, record))
    ("one_type", ["-t", "BLIMP_STATE"], lambda ds, d: d.msg.get_type() == "BLIMP_STATE"),
    # names are case-insensitive and may be comma separated
    ("two_types_lower_case", ["-t", "heartbeat,statustext"],
     lambda ds, d: d.msg.get_type() in ("HEARTBEAT", "STATUSTEXT")),
    # only what the ground station sent
    ("system_id", ["-s", "255"], lambda ds, d: d.msg.get_srcSystem() == 255),
    # a window of seconds since the first record, both ends included
    ("time_range", ["--from", "3", "--to", "6"], lambda ds, d: 3.0 <= rel_s(ds, d) <= 6.0),
    # a numeric comparison on a float field
    ("height_above", ["-t", "BLIMP_STATE", "-w", "height_m>1.2"],
     lambda ds, d: d.msg.get_type() == "BLIMP_STATE" and d.msg.height_m > 1.2),
    # an element of an array field (front vertical rotor pushing up: negative command)
    ("array_element", ["-w", "rotor[2]<0"],
     lambda ds, d: d.msg.get_type() == "BLIMP_STATE" and d.msg.rotor[2] < 0),
    # a bit of a bitmask (BLIMP_FAILSAFE_SETPOINT_TIMEOUT)
    ("bitmask", ["-w", "failsafe&1"],
     lambda ds, d: d.msg.get_type() == "BLIMP_STATE" and d.msg.failsafe & 1),
    # a text field, equality
    ("text_equal", ["-t", "PARAM_VALUE", "-w", "param_id==TEL_ATT_HZ"],
     lambda ds, d: d.msg.get_type() == "PARAM_VALUE" and d.msg.param_id == "TEL_ATT_HZ"),
    # two conditions: both must hold
    ("two_conditions", ["-w", "height_m>1.2", "-w", "armed==1", "-s", "1"],
     lambda ds, d: d.msg.get_type() == "BLIMP_STATE" and d.msg.height_m > 1.2
     and d.msg.armed == 1),
    # messages without the field never match (only STATUSTEXT has severity)
    ("field_only_in_one_type", ["-w", "severity<=2"],
     lambda ds, d: d.msg.get_type() == "STATUSTEXT" and d.msg.severity <= 2),
    # everything matches: no filter at all
    ("no_filter", [], lambda ds, d: True),
]


@pytest.mark.parametrize("case,args,pick", FILTERS, ids=[f[0] for f in FILTERS])
def test_filter_selects_what_the_oracle_selects(host_flight, decoded, case, args, pick):
    res = run_cli("dump", host_flight.path, "-f", "jsonl", *args)
    assert res.rc == 0, res.err
    rows = [json.loads(line) for line in res.out.splitlines()]
    expected = [(d.t_us, d.msg.get_type(), d.msg.get_srcSystem()) for d in decoded
                if pick(decoded, d)]
    assert [(r["t_us"], r["type"], r["sysid"]) for r in rows] == expected
    assert expected                        # each case selects something from this flight


def test_jsonl_carries_every_field(host_flight, decoded):
    res = run_cli("dump", host_flight.path, "-f", "jsonl", "-t", "BLIMP_STATE,PARAM_VALUE")
    rows = [json.loads(line) for line in res.out.splitlines()]
    msgs = [d for d in decoded if d.msg.get_type() in ("BLIMP_STATE", "PARAM_VALUE")]
    assert len(rows) == len(msgs)
    for row, d in zip(rows, msgs, strict=True):
        assert row["fields"] == {k: getattr(d.msg, k) for k in d.msg.get_fieldnames()}
        assert row["t_s"] == pytest.approx(rel_s(decoded, d), abs=1e-6)


def test_csv_has_one_column_per_value(host_flight, decoded):
    res = run_cli("dump", host_flight.path, "-f", "csv", "-t", "BLIMP_STATE")
    assert res.rc == 0
    table = list(csv.DictReader(io.StringIO(res.out)))
    states = [d for d in decoded if d.msg.get_type() == "BLIMP_STATE"]
    assert len(table) == len(states)
    for row, d in zip(table, states, strict=True):
        assert int(row["_t_us"]) == d.t_us
        assert (int(row["_sysid"]), int(row["_compid"])) == (1, 1)
        assert float(row["height_m"]) == d.msg.height_m          # repr round-trips exactly
        assert [float(row[f"rotor[{k}]"]) for k in range(4)] == list(d.msg.rotor)
        assert int(row["failsafe"]) == d.msg.failsafe


def test_text_is_pymavlink_rendering(host_flight, decoded):
    res = run_cli("dump", host_flight.path, "-t", "STATUSTEXT")
    lines = res.out.splitlines()
    texts = [d for d in decoded if d.msg.get_type() == "STATUSTEXT"]
    assert len(lines) == len(texts) == 2
    for line, d in zip(lines, texts, strict=True):
        assert line.endswith(str(d.msg))


REFUSED = [
    # (case, arguments, what stderr says)
    ("no_operator", ["-w", "height_m"], "bad condition"),
    ("no_field", ["-w", ">1"], "bad condition"),
    ("doubled_operator", ["-w", "height_m>>1"], "bad condition"),      # '>' then '>1' text
    ("text_ordered", ["-w", "text<abc"], "text value"),
    ("mask_not_integer", ["-w", "failsafe&x"], "integer mask"),
    ("csv_without_type", ["-f", "csv"], "exactly one --type"),
    ("csv_two_types", ["-f", "csv", "-t", "HEARTBEAT,ATTITUDE"], "exactly one --type"),
    # not a condition language: no code is evaluated
    ("python_expression", ["-w", "__import__('os').system('true')"], "bad condition"),
]


@pytest.mark.parametrize("case,args,says", REFUSED, ids=[r[0] for r in REFUSED])
def test_bad_arguments_are_refused(host_flight, case, args, says):
    res = run_cli("dump", host_flight.path, *args)
    assert res.rc == 2
    assert says in res.err
    assert res.out == ""
