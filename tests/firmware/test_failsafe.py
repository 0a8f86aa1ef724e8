"""The failsafe pure step (firmware/modules/failsafe.c) with time injected: the setpoint-timeout
hold, the link-loss descent and disarm, low battery with debounce and hysteresis, loop overrun,
and that every transition is reported as a changed bit."""

from __future__ import annotations

import ctypes as C

import pytest

SP_TIMEOUT, LINK_LOST, LOW_BATTERY, OVERRUN, ESTIMATOR = 0x01, 0x02, 0x04, 0x08, 0x10
NONE, HOLD, DESCEND, DISARM = 0, 1, 2, 3
S = 1_000_000  # us per second


class Params(C.Structure):
    _fields_ = [(n, C.c_float) for n in (
        "setpoint_timeout_s", "link_timeout_s", "land_height_m", "descent_max_s",
        "battery_low_v", "battery_hyst_v", "battery_debounce_s", "overrun_hold_s")]


class Inputs(C.Structure):
    _fields_ = [("armed", C.c_bool), ("armed_since_us", C.c_uint64),
                ("have_setpoint", C.c_bool), ("last_setpoint_us", C.c_uint64),
                ("have_link", C.c_bool), ("last_link_us", C.c_uint64),
                ("battery_v", C.c_float), ("overrun", C.c_bool), ("height_ok", C.c_bool),
                ("height_m", C.c_float)]


class State(C.Structure):
    _fields_ = [("flags", C.c_uint16), ("action", C.c_int), ("descent_start_us", C.c_uint64),
                ("battery_low_since_us", C.c_uint64), ("overrun_us", C.c_uint64),
                ("battery_low_run", C.c_bool), ("descending", C.c_bool)]


@pytest.fixture()
def fs(fwlib):
    for name, struct in (("params", Params), ("inputs", Inputs), ("state", State)):
        fn = getattr(fwlib, f"failsafe_sizeof_{name}")
        fn.restype = C.c_size_t
        assert fn() == C.sizeof(struct), f"failsafe_{name}_t layout changed"
    fwlib.failsafe_update.restype = C.c_uint16
    fwlib.failsafe_update.argtypes = [C.POINTER(State), C.POINTER(Params), C.POINTER(Inputs),
                                      C.c_uint64]
    return fwlib


def default_params() -> Params:
    return Params(1.0, 5.0, 0.15, 30.0, 3.5, 0.1, 2.0, 1.0)


def run_timeline(fs, inputs_at, t_end_s: float, step_s: float = 0.01, params=None):
    """Step from t=0 to t_end; inputs_at(t_us) -> Inputs.
    Returns [(t_s, flags, action, changed)]."""
    p = params or default_params()
    st = State()
    fs.failsafe_reset(C.byref(st))
    out = []
    n = int(round(t_end_s / step_s))
    for k in range(n + 1):
        t_us = 10 * S + int(round(k * step_s * S))   # start at 10 s of board time
        inp = inputs_at(t_us)
        changed = fs.failsafe_update(C.byref(st), C.byref(p), C.byref(inp), t_us)
        out.append(((t_us - 10 * S) / S, st.flags, st.action, changed))
    return out


def first_time(trace, pred):
    return next((t for t, flags, action, _ in trace if pred(flags, action)), None)


def armed_inputs(last_sp_s=None, last_link_s=None, height_m=1.0, battery_v=4.0):
    def at(t_us):
        return Inputs(armed=True, armed_since_us=10 * S,
                      have_setpoint=last_sp_s is not None,
                      last_setpoint_us=10 * S + int((last_sp_s or 0) * S),
                      have_link=last_link_s is not None,
                      last_link_us=10 * S + int((last_link_s or 0) * S),
                      battery_v=battery_v, overrun=False, height_ok=True, height_m=height_m)
    return at


def test_setpoint_timeout_holds_after_one_second(fs):
    # the last setpoint at t=0.5 s, the link alive throughout (heartbeats keep coming)
    def at(t_us):
        i = armed_inputs(last_sp_s=0.5)(t_us)
        i.last_link_us = t_us
        return i
    trace = run_timeline(fs, at, 3.0)
    assert first_time(trace, lambda f, a: f & SP_TIMEOUT) == pytest.approx(1.5, abs=0.011)
    assert first_time(trace, lambda f, a: a == HOLD) == pytest.approx(1.5, abs=0.011)
    assert first_time(trace, lambda f, a: f & LINK_LOST) is None
    # reported exactly once
    assert sum(1 for _, _, _, c in trace if c & SP_TIMEOUT) == 1


def test_timers_start_at_arming_not_at_boot(fs):
    # no setpoint and no link ever: the hold comes 1 s after arming, the descent 5 s after
    trace = run_timeline(fs, armed_inputs(), 6.0)
    assert first_time(trace, lambda f, a: a == HOLD) == pytest.approx(1.0, abs=0.011)
    assert first_time(trace, lambda f, a: a == DESCEND) == pytest.approx(5.0, abs=0.011)


def test_link_loss_descends_then_disarms_below_land_height(fs):
    # link lost at t=0 (last message then); the height falls 0.2 m/s from 1.0 m after t=5 s
    def at(t_us):
        t = (t_us - 10 * S) / S
        h = 1.0 - max(0.0, t - 5.0) * 0.2
        return armed_inputs(last_sp_s=0.0, last_link_s=0.0, height_m=h)(t_us)
    trace = run_timeline(fs, at, 12.0)
    assert first_time(trace, lambda f, a: a == DESCEND) == pytest.approx(5.0, abs=0.011)
    # 1.0 - 0.2 * (t - 5) <= 0.15  ->  t >= 9.25
    assert first_time(trace, lambda f, a: a == DISARM) == pytest.approx(9.25, abs=0.011)


def test_link_loss_descent_disarms_after_max_time_even_if_height_unknown(fs):
    def at(t_us):
        i = armed_inputs(last_sp_s=0.0, last_link_s=0.0, height_m=2.0)(t_us)
        i.height_ok = False
        return i
    p = default_params()
    p.descent_max_s = 3.0
    trace = run_timeline(fs, at, 10.0, params=p)
    assert first_time(trace, lambda f, a: a == DISARM) == pytest.approx(8.0, abs=0.011)
    assert first_time(trace, lambda f, a: f & ESTIMATOR) == 0.0


def test_link_back_before_disarm_cancels_the_descent(fs):
    # link lost from 0 to 6 s, back at 6 s with fresh setpoints
    def at(t_us):
        t = (t_us - 10 * S) / S
        last = 0.0 if t < 6.0 else t
        return armed_inputs(last_sp_s=last, last_link_s=last)(t_us)
    trace = run_timeline(fs, at, 8.0)
    assert first_time(trace, lambda f, a: a == DESCEND) == pytest.approx(5.0, abs=0.011)
    final_t, final_flags, final_action, _ = trace[-1]
    assert final_action == NONE and final_flags & (LINK_LOST | SP_TIMEOUT) == 0
    cleared = [t for t, _, _, c in trace if c & LINK_LOST]
    assert cleared == [pytest.approx(5.0, abs=0.011), pytest.approx(6.0, abs=0.011)]


BATTERY_CASES = [
    # (voltage over time, time the flag rises or None, time it clears or None)
    (lambda t: 3.4, 2.0, None),                              # low for good: raised after debounce
    (lambda t: 3.4 if t < 1.0 else 3.8, None, None),         # a 1 s dip: debounced away
    (lambda t: 3.4 if t < 3.0 else 3.55, 2.0, None),         # back inside hysteresis: stays up
    (lambda t: 3.4 if t < 3.0 else 3.7, 2.0, 3.0),           # above low + hyst: clears
    (lambda t: -1.0, None, None),                            # no reading: never raised
]


@pytest.mark.parametrize("volts,rise,clear", BATTERY_CASES)
def test_low_battery_debounce_and_hysteresis(fs, volts, rise, clear):
    def at(t_us):
        i = armed_inputs(last_sp_s=0.0, last_link_s=0.0)(t_us)
        i.last_setpoint_us = i.last_link_us = t_us
        i.battery_v = volts((t_us - 10 * S) / S)
        return i
    trace = run_timeline(fs, at, 5.0)
    up = first_time(trace, lambda f, a: f & LOW_BATTERY)
    assert (up is None) if rise is None else up == pytest.approx(rise, abs=0.011)
    if clear is not None:
        assert first_time([x for x in trace if x[0] > rise],
                          lambda f, a: not f & LOW_BATTERY) == pytest.approx(clear, abs=0.011)
    # low battery alone never changes what the blimp does
    assert all(a == NONE for _, _, a, _ in trace)


def test_overrun_flag_lasts_one_second(fs):
    def at(t_us):
        i = armed_inputs(last_sp_s=0.0, last_link_s=0.0)(t_us)
        i.last_setpoint_us = i.last_link_us = t_us
        i.overrun = abs((t_us - 10 * S) / S - 0.5) < 1e-9
        return i
    trace = run_timeline(fs, at, 2.0)
    on = [t for t, f, _, _ in trace if f & OVERRUN]
    assert on[0] == pytest.approx(0.5) and on[-1] == pytest.approx(1.49, abs=0.011)


def test_disarmed_blimp_has_no_timeouts(fs):
    def at(t_us):
        i = armed_inputs()(t_us)
        i.armed = False
        return i
    trace = run_timeline(fs, at, 10.0)
    assert all(f & (SP_TIMEOUT | LINK_LOST | ESTIMATOR) == 0 and a == NONE for _, f, a, _ in trace)
