"""The clock paces without changing what is simulated (sitl/clock.py, driven here by an injected
wall clock, never the real one), and the SITL board's file storage keeps the firmware's
parameters across a restart of the whole simulator (hal/storage.h through the firmware's own
PARAM_SET / PARAM_REQUEST_READ protocol).
"""

from __future__ import annotations

import math

import pytest

from sitl.clock import Clock, parse_speedup
from sitl.world import World

from .conftest import GroundStation, fly, needs_firmware


class FakeWall:
    def __init__(self):
        self.now = 100.0
        self.slept = []

    def wall(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


@pytest.mark.parametrize("speedup,sim_s,expected_sleep_s", [
    (1.0, 0.5, 0.5),      # real time: half a simulated second waits half a second
    (20.0, 1.0, 0.05),    # 20x: one simulated second in 50 ms
    (0.5, 0.1, 0.2),      # slow motion
])
def test_clock_sleeps_until_the_paced_moment(speedup, sim_s, expected_sleep_s):
    fake = FakeWall()
    clock = Clock(speedup, wall=fake.wall, sleep=fake.sleep)
    clock.wait_until(int(sim_s * 1e6))
    assert fake.slept == [pytest.approx(expected_sleep_s)]


def test_clock_reports_how_far_behind_it_is_and_never_sleeps_at_max():
    fake = FakeWall()
    clock = Clock(10.0, wall=fake.wall, sleep=fake.sleep)
    fake.now += 0.3                       # the CPU took 0.3 s for 1 simulated second (3.3x)
    clock.wait_until(1_000_000)
    assert fake.slept == [] and clock.behind_s == pytest.approx(0.2)
    fast = Clock(math.inf, wall=fake.wall, sleep=fake.sleep)
    fast.wait_until(10**12)
    assert fake.slept == []


@pytest.mark.parametrize("text,value", [
    ("max", math.inf),   # as fast as the CPU allows
    ("1", 1.0),          # real time
    ("12.5", 12.5),
])
def test_parse_speedup(text, value):
    assert parse_speedup(text) == value


@pytest.mark.parametrize("text", ["0", "-3", "nan", "inf", "fast", ""])
def test_parse_speedup_refuses_nonsense(text):
    with pytest.raises(ValueError):
        parse_speedup(text)


@needs_firmware
def test_parameters_persist_in_storage_files_across_restarts(tmp_path):
    with World(1, seed=1, cameras=False, radio="ideal", storage_root=tmp_path) as world:
        gs = GroundStation(world, 1)
        fly(world, [gs], 0.5)
        gs.mav.param_set_send(1, 1, b"TEL_STATE_HZ", 5.0,
                              gs.dialect.MAV_PARAM_TYPE_REAL32)
        fly(world, [gs], 5.0)             # the firmware saves once the value has settled
        assert gs.latest["PARAM_VALUE"].param_value == 5.0
    assert (tmp_path / "blimp1" / "slot0.bin").stat().st_size > 0
    with World(1, seed=1, cameras=False, radio="ideal", storage_root=tmp_path) as world:
        gs = GroundStation(world, 1)
        fly(world, [gs], 0.5)
        gs.mav.param_request_read_send(1, 1, b"TEL_STATE_HZ", -1)
        fly(world, [gs], 0.5)
        value = gs.latest["PARAM_VALUE"]
        assert value.param_id == "TEL_STATE_HZ" and value.param_value == 5.0
        # And the firmware really uses it: about 5 BLIMP_STATE per second now.
        before = gs.counts.get("BLIMP_STATE", 0)
        fly(world, [gs], 4.0)
        assert abs((gs.counts["BLIMP_STATE"] - before) / 4.0 - 5.0) <= 0.5
