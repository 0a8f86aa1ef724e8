"""The whole firmware loop on the host board (fw_init / fw_step with injected sensors and time):
setpoint validation, the modes' effect on the rotors through the mixer, the height loop's sign,
and the failsafe timeline as the vehicle snapshot reports it."""

from __future__ import annotations

import math

import pytest

from tests.firmware.hostboard import FOLLOWER, HOLD, OPERATOR, Board, G

SP_TIMEOUT, LINK_LOST = 0x01, 0x02
OK, NOT_FINITE, RANGE, BAD_MODE = 0, 1, 2, 3


@pytest.fixture()
def board(fwlib) -> Board:
    b = Board(fwlib)
    b.run_for(2.0, range_m=1.0)     # filters settle: level, 1 m above the floor
    return b


SETPOINT_CASES = [
    # (case, setpoint kwargs, expected result)
    ("valid_operator", dict(mode=OPERATOR, fx=0.1, fz=-0.05, yaw=0.01), OK),
    ("valid_follower", dict(mode=FOLLOWER, pitch=0.1, height=1.5), OK),
    ("nan_force", dict(mode=OPERATOR, fx=math.nan), NOT_FINITE),
    ("inf_torque", dict(mode=OPERATOR, yaw=math.inf), NOT_FINITE),
    ("nan_in_unused_field", dict(mode=OPERATOR, height=math.nan), NOT_FINITE),
    ("force_too_big", dict(mode=OPERATOR, fx=10.0), RANGE),
    ("torque_too_big", dict(mode=OPERATOR, yaw=-1.0), RANGE),
    ("pitch_too_steep", dict(mode=FOLLOWER, pitch=0.8, height=1.0), RANGE),
    ("height_negative", dict(mode=FOLLOWER, height=-0.1), RANGE),
    ("height_above_ceiling_limit", dict(mode=FOLLOWER, height=50.0), RANGE),
    ("unknown_mode", dict(mode=7), BAD_MODE),
]


@pytest.mark.parametrize("case,kw,want", SETPOINT_CASES, ids=[c[0] for c in SETPOINT_CASES])
def test_setpoint_validation(board, case, kw, want):
    board.arm()
    board.setpoint(mode=OPERATOR, fx=0.05)   # a valid one in force before
    board.step()
    before = board.rotors()
    rejected = board.status.setpoints_rejected
    assert board.setpoint(**kw) == want
    board.step()
    if want == OK:
        assert board.status.setpoints_rejected == rejected
    else:
        # counted, and the previous setpoint still flies: nothing of the bad one applied
        assert board.status.setpoints_rejected == rejected + 1
        assert board.rotors()["left"] == pytest.approx(before["left"], abs=1e-3)
        assert board.status.mode == OPERATOR


def test_disarmed_rotors_stay_off(board):
    board.setpoint(mode=OPERATOR, fx=0.1, fz=-0.1)
    board.run_for(0.5, range_m=1.0)
    assert all(v == 0.0 for v in board.rotors().values())
    assert not board.status.armed


OPERATOR_CASES = [
    # (case, setpoint, check on the rotors)
    ("forward", dict(fx=0.06), lambda r: r["left"] > 0.2 and r["left"] == pytest.approx(r["right"],
                                                                                       abs=1e-3)),
    ("yaw_right", dict(yaw=0.005), lambda r: r["left"] > 0.05 and r["right"] < -0.05),
    ("climb", dict(fz=-0.06), lambda r: r["front"] > 0.2 and r["rear"] > 0.2),
    ("descend", dict(fz=0.06), lambda r: r["front"] < -0.2 and r["rear"] < -0.2),
]


@pytest.mark.parametrize("case,sp,check", OPERATOR_CASES, ids=[c[0] for c in OPERATOR_CASES])
def test_operator_mode_reaches_the_rotors(board, case, sp, check):
    board.arm()
    board.setpoint(mode=OPERATOR, **sp)
    board.step(range_m=1.0)
    r = board.rotors()
    assert check(r), r
    assert board.status.mode == OPERATOR


@pytest.mark.parametrize("measured_m,sign", [(0.8, +1), (1.2, -1)],
                         ids=["below_target_pushes_up", "above_target_pushes_down"])
def test_follower_height_loop_sign(fwlib, measured_m, sign):
    b = Board(fwlib)
    b.run_for(2.0, range_m=measured_m)
    b.arm()
    b.setpoint(mode=FOLLOWER, height=1.0)
    b.step(5, range_m=measured_m)
    r = b.rotors()
    assert sign * r["front"] > 0.01 and sign * r["rear"] > 0.01, r


def test_failsafe_timeline_hold_then_descend_then_disarm(board):
    board.arm()
    board.setpoint(mode=OPERATOR, fx=0.05)
    board.run_for(0.5, range_m=1.0)
    assert board.status.mode == OPERATOR and board.status.failsafe == 0
    assert board.rotors()["left"] > 0.1
    # no setpoint and no link from here: at 1.0 s after the last one -> HOLD, forward force off
    board.run_for(0.6, range_m=1.0)
    s = board.status
    assert s.failsafe & SP_TIMEOUT and not s.failsafe & LINK_LOST
    assert s.mode == HOLD
    assert abs(board.rotors()["left"]) < 1e-3 and abs(board.rotors()["right"]) < 1e-3
    # the hold keeps the height it began at (1.0 m): a smooth 8 cm sag (range and accelerometer
    # consistent: h = 1 - 0.04 (1 - cos(2 pi t / T))) pushes up at its bottom
    t_sag, period = board.t_s, 2.0

    def sag(b):
        w = 2 * math.pi / period
        t = b.t_s - t_sag
        b.imu((0.0, 0.0, 0.0), (0.0, 0.0, -(G + 0.04 * w * w * math.cos(w * t))))
        b.altimeter(1.0 - 0.04 * (1 - math.cos(w * t)))
    board.run_for(period / 2, each=sag)
    assert board.status.estimator_health & 0x02, "height estimate lost"
    assert board.status.height_m == pytest.approx(0.92, abs=0.02)
    assert board.rotors()["front"] > 0.01 and board.rotors()["rear"] > 0.01
    board.run_for(period / 2, each=sag)
    board.level()
    # at 5 s -> link lost: the hold target sinks; once the height is below FS_LAND_HEIGHT: disarm
    board.run_for(2.2, range_m=1.0)
    assert board.status.failsafe & LINK_LOST and board.status.armed
    # the descent target sinks at FS_DESCENT_RATE: a blimp that stays at 1.0 m is pushed down
    board.run_for(2.0, range_m=1.0)
    assert board.rotors()["front"] < -0.01 and board.rotors()["rear"] < -0.01
    heights = []

    def sinking(b):
        heights.append(max(0.05, 1.0 - 0.15 * (b.t_s - t_descent)))
        b.altimeter(heights[-1])
    t_descent = board.t_s
    board.run_for(8.0, each=sinking)
    assert not board.status.armed
    assert all(v == 0.0 for v in board.rotors().values())
    # it disarmed once the estimate was near the land height (0.15 m), not before 0.3 m
    assert min(heights) <= 0.2


def test_loop_rate_and_overrun_count(board):
    assert board.status.loop_rate_hz == 100
    before = board.status.loop_overruns
    board.t_us += 5 * board.period_us     # the board missed five periods
    board.step()
    assert board.status.loop_overruns == before + 1
