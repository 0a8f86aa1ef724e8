"""`blimp-log summary` on tlogs recorded from the real firmware, on the host board and in a
`blimp-sitl run` swarm (issue 9): every value is computed here from the written frames, decoded one
by one with pymavlink, and compared with the JSON summary; then each flight's designed events
(downlink loss, failsafe, leader switch, parameter change) must be among them."""

from __future__ import annotations

import json
from collections import Counter, defaultdict

import pytest

from tests.tools import sitlflight
from tests.tools.conftest import run_cli
from tests.tools.hostflight import EPOCH_US, PARAM, PARAM_NEW, SWITCH_FROM, SWITCH_TO, param_default


def summary_of(flight) -> dict:
    res = run_cli("summary", "--json", flight.path)
    assert res.rc == 0, res.err
    return json.loads(res.out)


@pytest.fixture(scope="module")
def recorded_summary(recorded):
    flight, decoded = recorded
    return summary_of(flight), decoded


def by_type(decoded, name):
    return [d for d in decoded if d.msg.get_type() == name]


def rel_s(decoded, t_us):
    return (t_us - decoded[0].t_us) / 1e6


# ---- every value against the oracle, on both flights ----

def test_duration_is_first_to_last_record(recorded_summary):
    summary, decoded = recorded_summary
    assert summary["start_us"] == decoded[0].t_us
    assert summary["duration_s"] == pytest.approx((decoded[-1].t_us - decoded[0].t_us) / 1e6)
    assert summary["file"]["records"] == len(decoded)
    assert summary["file"]["damage"] is None


def test_systems_are_the_heartbeat_senders(recorded_summary, dialect):
    summary, decoded = recorded_summary
    expected = {}
    for d in by_type(decoded, "HEARTBEAT"):
        m = d.msg
        names = (dialect.enums["MAV_TYPE"][m.type].name,
                 dialect.enums["MAV_AUTOPILOT"][m.autopilot].name)
        expected[(m.get_srcSystem(), m.get_srcComponent())] = names
    got = {(s["sysid"], int(c)): (v["type"], v["autopilot"])
           for s in summary["systems"] for c, v in s["components"].items()}
    assert got == expected
    assert got[(1, 1)] == ("MAV_TYPE_AIRSHIP", "MAV_AUTOPILOT_GENERIC")   # a blimp
    assert got[(255, 190)][0] == "MAV_TYPE_GCS"                           # our ground station


def test_counts_and_rates_per_system(recorded_summary):
    summary, decoded = recorded_summary
    counts = defaultdict(Counter)
    times = defaultdict(list)
    for d in decoded:
        counts[d.msg.get_srcSystem()][d.msg.get_type()] += 1
        times[d.msg.get_srcSystem()].append(rel_s(decoded, d.t_us))
    assert [s["sysid"] for s in summary["systems"]] == sorted(counts)
    for s in summary["systems"]:
        sysid = s["sysid"]
        span = max(times[sysid]) - min(times[sysid])
        assert s["counts"] == dict(counts[sysid])
        assert s["messages"] == sum(counts[sysid].values())
        for name, n in counts[sysid].items():
            assert s["rates_hz"][name] == pytest.approx(n / span)


def oracle_gaps(decoded, threshold_us=1_000_000):
    last, gaps = {}, []
    for d in decoded:
        sysid = d.msg.get_srcSystem()
        if sysid in last and (d.t_us - last[sysid]) > threshold_us:
            gaps.append((sysid, rel_s(decoded, last[sysid]), (d.t_us - last[sysid]) / 1e6))
        last[sysid] = d.t_us
    return gaps


def test_link_gaps_are_silences_over_one_second(recorded_summary):
    summary, decoded = recorded_summary
    got = [(g["sysid"], g["start_s"], g["length_s"]) for g in summary["gaps"]]
    assert got == [pytest.approx(e) for e in oracle_gaps(decoded)]


def oracle_failsafe(decoded, dialect):
    events, bits = [], {}
    for d in decoded:
        m = d.msg
        sysid = m.get_srcSystem()
        if m.get_type() == "BLIMP_STATE":
            for bit in (1, 2, 4, 8, 16):
                if (bits.get(sysid, 0) ^ m.failsafe) & bit:
                    events.append((rel_s(decoded, d.t_us), sysid, "BLIMP_STATE",
                                   dialect.enums["BLIMP_FAILSAFE"][bit].name,
                                   bool(m.failsafe & bit)))
            bits[sysid] = m.failsafe
        elif m.get_type() == "STATUSTEXT" and m.text.startswith("failsafe"):
            events.append((rel_s(decoded, d.t_us), sysid, "STATUSTEXT", m.text,
                           m.text.startswith("failsafe on")))
    return events


def test_failsafe_events_from_state_bits_and_texts(recorded_summary, dialect):
    summary, decoded = recorded_summary
    got = [(e["t_s"], e["sysid"], e["source"], e["flag"], e["on"]) for e in summary["failsafe"]]
    assert got == oracle_failsafe(decoded, dialect)


def oracle_roles(decoded):
    switches, alerts, prev = [], [], None
    for d in by_type(decoded, "BLIMP_SWARM_ROLE"):
        m = d.msg
        if prev is None or (prev.epoch, prev.leader_sysid) != (m.epoch, m.leader_sysid):
            switches.append((rel_s(decoded, d.t_us), m.epoch,
                             None if prev is None else prev.leader_sysid, m.leader_sysid))
        if m.pending_leader_sysid and (prev is None or not prev.pending_leader_sysid):
            alerts.append((rel_s(decoded, d.t_us), "leader switch pending"))
        prev = m
    return switches, alerts


def test_leader_switches_and_pending_alert(recorded_summary):
    summary, decoded = recorded_summary
    switches, alerts = oracle_roles(decoded)
    got = [(e["t_s"], e["epoch"], e["leader_from"], e["leader_to"]) for e in summary["leader"]]
    assert got == switches
    assert [(a["t_s"], a["kind"]) for a in summary["alerts"]] == alerts


def oracle_params(decoded):
    seen, changes = {}, []
    for d in by_type(decoded, "PARAM_VALUE"):
        m = d.msg
        key = (m.get_srcSystem(), m.param_id)
        if key in seen and seen[key] != m.param_value:
            changes.append((rel_s(decoded, d.t_us), m.get_srcSystem(), m.param_id, seen[key],
                            m.param_value))
        seen[key] = m.param_value
    return changes


def test_changed_parameters_only(recorded_summary):
    summary, decoded = recorded_summary
    got = [(p["t_s"], p["sysid"], p["name"], p["old"], p["new"])
           for p in summary["params_changed"]]
    assert got == oracle_params(decoded)


# ---- the events each flight was designed to produce ----

DESIGNED = [
    # (case, flight, what the summary must hold)
    # the radio downlink was cut at 9.0 s of simulated time for 1.5 s
    ("host_downlink_loss", "host",
     lambda s, st: [(g["sysid"], round(g["start_s"] + st, 1)) for g in s["gaps"]] == [(1, 9.0)]),
    # setpoints stopped at 6 s and resumed at 8 s: the timeout bit rose once and fell once
    ("host_setpoint_timeout_rises_and_falls", "host",
     lambda s, st: [(e["flag"], e["on"]) for e in s["failsafe"] if e["source"] == "BLIMP_STATE"]
     == [("BLIMP_FAILSAFE_SETPOINT_TIMEOUT", True), ("BLIMP_FAILSAFE_SETPOINT_TIMEOUT", False)]),
    # roles announced with leader 1, then epoch 2 with leader 2
    ("host_leader_switch", "host",
     lambda s, st: [(e["leader_from"], e["leader_to"]) for e in s["leader"]]
     == [(None, SWITCH_FROM), (SWITCH_FROM, SWITCH_TO)]),
    # PARAM_REQUEST_LIST (the default of params.toml), then PARAM_SET to PARAM_NEW
    ("host_param_set", "host",
     lambda s, st: [(p["name"], p["old"], p["new"]) for p in s["params_changed"]]
     == [(PARAM, param_default(PARAM), PARAM_NEW)]),
    # blimp-sitl's three blimps answer as airships with sysids 1..3
    ("sitl_three_airships", "sitl",
     lambda s, st: [sy["sysid"] for sy in s["systems"]
                    if sy["components"].get("1", {}).get("type") == "MAV_TYPE_AIRSHIP"]
     == [1, 2, 3]),
    # blimp 3 was armed but never given a setpoint: only it times out
    ("sitl_only_starved_blimp_times_out", "sitl",
     lambda s, st: {(e["sysid"], e["flag"], e["on"]) for e in s["failsafe"]
                    if e["source"] == "BLIMP_STATE"}
     == {(3, "BLIMP_FAILSAFE_SETPOINT_TIMEOUT", True)}),
    # leader 1, a pending request for 2, then epoch 2 with leader 2
    ("sitl_leader_switch", "sitl",
     lambda s, st: [(e["leader_from"], e["leader_to"]) for e in s["leader"]]
     == [(None, 1), (1, 2)]),
    # TEL_SYS_HZ of blimp 2 read (its default), then set to the default + 1
    ("sitl_param_set_on_blimp_2", "sitl",
     lambda s, st: [(p["sysid"], p["name"], p["old"], p["new"]) for p in s["params_changed"]]
     == [(2, sitlflight.PARAM, param_default(sitlflight.PARAM),
          param_default(sitlflight.PARAM) + 1.0)]),
]


@pytest.mark.parametrize("case,which,check", DESIGNED, ids=[c[0] for c in DESIGNED])
def test_designed_events_are_reported(request, case, which, check):
    flight = request.getfixturevalue(f"{which}_flight")
    summary = summary_of(flight)
    # simulated time of the first record (host flight: time 0 is EPOCH_US)
    start_s = (summary["start_us"] - EPOCH_US) / 1e6 if which == "host" else 0.0
    assert check(summary, start_s)


def test_text_summary_names_the_same_events(host_flight):
    summary = summary_of(host_flight)
    res = run_cli("summary", host_flight.path)
    assert res.rc == 0
    assert "MAV_TYPE_AIRSHIP" in res.out
    assert f"{PARAM}: {param_default(PARAM):g} -> {PARAM_NEW:g}" in res.out
    gap = summary["gaps"][0]
    assert f"sysid 1: silent from {gap['start_s']:.3f} s for {gap['length_s']:.3f} s" in res.out
    assert f"epoch 2: leader {SWITCH_FROM} -> {SWITCH_TO}" in res.out


GAP_CASES = [
    # (case, --gap threshold [s], gaps of the blimp expected)
    ("default_finds_downlink_loss", None, 1),
    ("long_threshold_finds_none", 5.0, 0),
]


@pytest.mark.parametrize("case,gap,n", GAP_CASES, ids=[c[0] for c in GAP_CASES])
def test_gap_threshold_option(host_flight, case, gap, n):
    args = ["summary", "--json", host_flight.path] + ([] if gap is None else ["--gap", gap])
    res = run_cli(*args)
    assert len([g for g in json.loads(res.out)["gaps"] if g["sysid"] == 1]) == n
