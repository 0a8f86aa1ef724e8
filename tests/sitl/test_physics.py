"""Airframe physics against hand calculations (issue 4, tests): neutral trim hovers, a heavy trim
sinks at the drag-limited speed, the swing period follows the pendulum formula of the configured
geometry, forward thrust reaches the drag-limited speed and pitches the nose up by the moment
balance, the rotors lag and saturate, collisions are detected and reported. No firmware here:
rotor commands are set directly (open loop).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.airframe import Airframes
from sitl.frames import GRAVITY_M_S2, euler_to_quat
from sitl.params import ROOM_PRESETS, AirframeParams, RoomParams, SimParams, room_preset
from sitl.world import World

AF = AirframeParams()
BIG_ROOM = RoomParams(length_m=60.0, width_m=60.0, height_m=30.0)


def world(n=1, airframe=AF, room=BIG_ROOM, scenario="line"):
    return World(n, seed=1, scenario=scenario, firmware=False, cameras=False,
                 params=SimParams(airframe=airframe, room=room))


def drag_limited_speed(force_n: float, lin: float, quad: float) -> float:
    """Solve force = lin * v + quad * v^2 for v >= 0."""
    return (-lin + math.sqrt(lin * lin + 4 * quad * force_n)) / (2 * quad)


def test_neutral_trim_hovers():
    w = world()
    h0 = w.height_m().copy()
    w.step(20.0)
    # Weight equals buoyancy and nothing else acts: not a millimetre of drift in 20 s.
    assert np.abs(w.height_m() - h0).max() < 1e-3
    assert np.abs(w.af.nu).max() < 1e-6


@pytest.mark.parametrize("trim_n", [
    0.002,   # 0.2 g heavy: sinks
    -0.003,  # 0.3 g light: rises
])
def test_trim_offset_moves_at_drag_limited_speed(trim_n):
    w = world(airframe=replace(AF, trim_offset_n=trim_n), scenario="line")
    w.af.p[0, 2] = -15.0
    w.step(40.0)
    expected = drag_limited_speed(abs(trim_n), AF.drag_linear[2], AF.drag_quadratic[2])
    v_down = w.af.velocity_world()[0, 2]
    assert math.copysign(1.0, v_down) == math.copysign(1.0, trim_n)
    assert abs(abs(v_down) - expected) < 0.01 * expected


def swing_period_s(axis: int) -> float:
    """Small-amplitude period of the free-floating pendulum (pitch axis=4, roll axis=3): the
    restoring moment m g z_g theta against the inertia about the CB plus added inertia, minus
    what the coupled surge/sway motion takes away, m^2 z_g^2 / (m + added mass); the linear
    damping shifts it by sqrt(1 - zeta^2)."""
    m, zg = AF.total_mass_kg, AF.cg_below_cb_m
    i_rb = AF.inertia_kg_m2[axis - 3] + AF.added_inertia_kg_m2[axis - 3]
    m_trans = m + AF.added_mass_kg[1 if axis == 3 else 0]
    i_eff = i_rb - (m * zg) ** 2 / m_trans
    k = m * GRAVITY_M_S2 * zg
    omega0 = math.sqrt(k / i_eff)
    zeta = AF.drag_linear[axis] / (2 * math.sqrt(k * i_eff))
    return 2 * math.pi / (omega0 * math.sqrt(1 - zeta * zeta))


@pytest.mark.parametrize("axis", [
    4,  # pitch swing (front/back), the one the swing reducer damps
    3,  # roll swing (side to side)
])
def test_swing_period_matches_pendulum_formula(axis):
    w = world()
    tilt = 0.03
    w.af.q[0] = euler_to_quat(tilt if axis == 3 else 0.0, tilt if axis == 4 else 0.0, 0.0)
    w.af.sync()
    angles, times = [], []
    for _ in range(6000):                      # 15 s
        w.step(0.0025)
        angles.append(w.euler_rad()[0, axis - 3])
        times.append(w.time_us * 1e-6)
    a, t = np.array(angles), np.array(times)
    # Downward zero crossings, interpolated; the mean spacing is the period.
    idx = np.nonzero((a[:-1] > 0) & (a[1:] <= 0))[0]
    cross = t[idx] + (t[idx + 1] - t[idx]) * a[idx] / (a[idx] - a[idx + 1])
    measured = float(np.mean(np.diff(cross)))
    assert len(cross) >= 5
    assert abs(measured - swing_period_s(axis)) < 0.005 * swing_period_s(axis)


@pytest.mark.parametrize("command", [
    0.2,   # gentle cruise
    0.5,   # half thrust on both horizontal rotors
])
def test_forward_thrust_reaches_drag_limited_speed_and_pitches_up(command):
    w = world()
    w.af.p[0] = [5.0, 30.0, -10.0]
    w.set_rotor_commands(1, [command, command, 0.0, 0.0])
    w.step(30.0)
    # The thrust onset leaves a lightly damped swing: average over two whole swing periods.
    surge, pitch = [], []
    for _ in range(int(round(2 * swing_period_s(4) / 0.0025))):
        w.step(0.0025)
        surge.append(w.af.v[0, 0])
        pitch.append(w.euler_rad()[0, 1])
    force = 2 * command * AF.rotors[0].thrust_max_n
    # Steady state with neutral trim: along body x thrust = drag (gravity and buoyancy cancel).
    expected_u = drag_limited_speed(force, AF.drag_linear[0], AF.drag_quadratic[0])
    assert abs(np.mean(surge) - expected_u) < 0.005 * expected_u
    # Moment about the CB: thrust 0.23 m below it against gravity at the CG (paper eq 4's
    # coupling): m g z_g sin(theta) = z_rotor F, nose up.
    z_rotor = AF.rotors[0].position_m[2]
    expected_pitch = math.asin(z_rotor * force / (AF.total_mass_kg * GRAVITY_M_S2
                                                  * AF.cg_below_cb_m))
    assert abs(np.mean(pitch) - expected_pitch) < 0.01 * expected_pitch


def test_rotor_thrust_lags_first_order():
    af = Airframes(AF, 1)
    af.set_commands(np.array([[1.0, 0.0, 0.0, 0.0]]))
    tau = AF.rotors[0].time_constant_s
    for _ in range(int(round(tau / 0.0025))):
        af.step(0.0025)
    # After one time constant a first-order lag has covered 1 - 1/e of the step.
    assert abs(af.rotor_state[0, 0] - (1 - math.exp(-1))) < 1e-9


@pytest.mark.parametrize("command,expected", [
    (2.0, 1.0),        # above full thrust: saturates at +1
    (-5.0, -1.0),      # full reverse
    (float("nan"), 0.0),  # garbage: stopped
])
def test_rotor_command_saturates(command, expected):
    af = Airframes(AF, 1)
    af.set_commands(np.array([[command, 0.0, 0.0, 0.0]]))
    assert af.rotor_cmd[0, 0] == expected


def test_heavy_blimp_hits_floor_bounces_and_rests_on_it():
    trim = 0.02
    w = world(airframe=replace(AF, trim_offset_n=trim), room=RoomParams())
    w.step(30.0)
    floors = [c for c in w.collisions if c.other == "floor"]
    # First impact at about the drag-limited sink speed (1.2 m of fall is enough to reach it).
    sink = drag_limited_speed(trim, AF.drag_linear[2], AF.drag_quadratic[2])
    assert abs(floors[0].speed_m_s - sink) < 0.05 * sink
    # Each bounce (restitution 0.3) is one report, not one per step in contact; then it rests.
    assert 1 <= len(floors) < 10
    assert floors[-1].time_us < 15_000_000
    # Resting on the gondola's lowest point: no penetration, no sinking through.
    bottom_z = w.af.point_world(AF.gondola_bottom_m)[0, 2]
    assert -0.01 < bottom_z <= 1e-9
    assert abs(w.af.velocity_world()[0, 2]) < 1e-3


def test_flying_into_a_wall_is_reported():
    w = world(room=RoomParams())
    w.set_rotor_commands(1, [0.6, 0.6, 0.0, 0.0])
    w.step(30.0)
    walls = [c.other for c in w.collisions]
    assert "wall_x1" in walls                    # heading north into the far wall
    # Pushed back out: the hull's extent along x (pitched, so under a) ends at the wall.
    extent_x = math.sqrt(float(np.sum(w.af.rot[0, 0, :] ** 2 * np.array(AF.semi_axes_m) ** 2)))
    assert w.af.p[0, 0] + extent_x <= RoomParams().length_m + 1e-9


def test_the_hall_preset_moves_the_walls_out():
    """The same 10 s push north from the room's middle (where the scenarios start): in the lab
    (12 m long) the far wall stops the blimp at 11.6 m; in the hall (30 m x 20 m x 6 m,
    ROOM_PRESETS) it flies on 10.5 m, to 25.5 m, and touches nothing."""
    flights = {}
    for name in ("lab", "hall"):
        w = world(room=ROOM_PRESETS[name])
        start = w.af.p[0, :2].copy()
        w.set_rotor_commands(1, [0.6, 0.6, 0.0, 0.0])
        w.step(10.0)
        flights[name] = (start, w.af.p[0, 0], [c.other for c in w.collisions])
    hall = ROOM_PRESETS["hall"]
    assert (hall.length_m, hall.width_m, hall.height_m) == (30.0, 20.0, 6.0)
    assert np.allclose(flights["hall"][0], (15.0, 10.0), atol=2.0)
    assert "wall_x1" in flights["lab"][2] and flights["lab"][1] < 12.0
    assert flights["hall"][2] == [] and flights["hall"][1] - flights["hall"][0][0] > 10.0
    with pytest.raises(ValueError, match="unknown room 'gym'; known: hall, lab"):
        room_preset("gym")


def test_two_blimps_colliding_are_both_reported():
    w = world(n=2, room=RoomParams(), scenario="line")
    # Blimp 2 starts 1.5 m behind blimp 1, both heading north: push blimp 2 into blimp 1.
    w.set_rotor_commands(2, [0.5, 0.5, 0.0, 0.0])
    w.step(10.0)
    pairs = {(c.blimp, c.other) for c in w.collisions}
    assert (1, "blimp:0") in pairs and (0, "blimp:1") in pairs
    sep = np.linalg.norm(w.af.p[0] - w.af.p[1])
    assert sep > 2 * 0.6 * AF.semi_axes_m[0] * 0.9   # pushed apart, not passed through


def test_contact_time_is_how_long_the_hulls_touch():
    w = world(n=2, room=RoomParams(), scenario="line")
    assert w.room.contact_s(w.time_us) == 0.0
    w.set_rotor_commands(2, [0.5, 0.5, 0.0, 0.0])   # blimp 2 pushes into blimp 1 and keeps on
    touching = []
    for _ in range(4000):                         # one physics step at a time
        w.step(w.dt_us * 1e-6)
        touching.append(bool(w.room._pair_contact[0, 1]))  # the room's own overlap test
    total = w.room.contact_s(w.time_us)
    # the physics steps that found the hulls overlapping, each one step long
    assert sum(touching) > 0 and total == pytest.approx(sum(touching) * w.dt_us * 1e-6)
    starts = sum(1 for c in w.collisions if c.other == "blimp:1")
    assert starts >= 1


@pytest.mark.parametrize("dt_s,calls,expected_us", [
    (0.001, 10, 10_000),     # steps smaller than the 2.5 ms physics step add up
    (0.0001, 1000, 100_000),
    (0.02, 3, 60_000),       # whole multiples
])
def test_small_steps_add_up_to_the_requested_time(dt_s, calls, expected_us):
    w = world()
    for _ in range(calls):
        w.step(dt_s)
    assert abs(w.time_us - expected_us) <= w.dt_us / 2


def test_contacts_found_by_the_culled_checks_are_those_of_a_check_every_step():
    # The room skips its exact tests while every hull's bounding sphere is clear (of the walls,
    # of the others): a world checked that way flies bit for bit as one tested at every step.
    def crash(every_step: bool):
        w = World(4, seed=3, scenario="line", firmware=False, cameras=False,
                  params=SimParams(airframe=replace(AF, trim_offset_n=0.01)))
        # the column's rear three push into the blimps ahead (heavy: they sink to the floor
        # on the way), the leader turns off towards a wall
        w.af.set_commands(np.array([[0.6, 0.2, 0.0, 0.0]] + [[0.5, 0.5, 0.0, 0.0]] * 3))
        if every_step:
            room = w.room

            def resolve(af, time_us):
                room._next_check_us = 0             # no clearance schedule
                room._in_contact_any = True         # never cull the exact wall test
                return type(room).resolve(room, af, time_us)
            room.resolve = resolve
        w.step(12.0)
        return w

    culled, every = crash(False), crash(True)
    assert len(every.collisions) > 20                   # walls and pairs, many contacts
    assert {c.other for c in every.collisions} & {"floor", "ceiling"}
    assert any(c.other.startswith("blimp") for c in every.collisions)
    assert culled.collisions == every.collisions
    np.testing.assert_array_equal(culled.af.p, every.af.p)
    np.testing.assert_array_equal(culled.af.nu, every.af.nu)


def test_the_truth_log_names_the_room(tmp_path):
    """The ground-truth CSV carries the room's box (`# room_m=`), so that what draws it (the
    UI's truth view) needs no guess; the UI's TruthTail reads it back."""
    from blimpspec.truth import parse_room
    from groundstation.ui.truth import TruthTail

    log = tmp_path / "truth.csv"
    hall = ROOM_PRESETS["hall"]
    with World(1, seed=1, scenario="line", firmware=False, cameras=False, log_path=log,
               params=SimParams(room=hall)) as w:
        w.step(0.1)
    rooms = [parse_room(line) for line in log.read_text().splitlines() if line.startswith("#")]
    assert [r for r in rooms if r] == [(30.0, 20.0, 6.0)]
    tail = TruthTail(log)
    assert tail.poll() and tail.room == (30.0, 20.0, 6.0)
