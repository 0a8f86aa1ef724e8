"""The real firmware in the loop (firmware/boards/sitl, one private library copy per blimp): it
arms on command, holds a follower height target within 5 cm after settling (BLIMP_SETPOINT mode
FOLLOWER, issue 4), each instance answers with its own system id and state, a reboot command
restarts only that instance, a blimp whose ground station goes silent raises the link-loss
failsafe, and operator/follower setpoints move the airframe with the dialect's signs (mixer and
rotor geometry agree). Flight scripts built from conftest helpers.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitl.world import World

from .conftest import (
    GroundStation,
    altimeter_height_m,
    fly,
    needs_firmware,
    wait_until,
    wait_until_armed,
    wait_until_height,
)

pytestmark = needs_firmware


@needs_firmware
def test_firmware_holds_follower_height_within_5_cm():
    with World(1, seed=11, scenario="line", cameras=False, radio="wifi") as world:
        gs = GroundStation(world, 1)
        wait_until_armed(world, gs)
        target = 1.45                      # altimeter height; it starts at 0.94 m

        def hold(g):
            g.follower_setpoint(height_m=target)

        wait_until_height(world, [gs], target, 0.05, timeout_s=20.0, setpoint=hold)
        fly(world, [gs], 10.0, hold)       # settling
        worst = 0.0
        for _ in range(100):               # then 10 s of hold, checked every 0.1 s
            fly(world, [gs], 0.1, hold)
            worst = max(worst, abs(float(altimeter_height_m(world)[0]) - target))
        assert worst < 0.05
        state = gs.latest["BLIMP_STATE"]
        assert state.mode == gs.dialect.BLIMP_SETPOINT_MODE_FOLLOWER and state.failsafe == 0
        # The firmware's own estimate agrees with the truth it never sees.
        assert abs(state.height_m - float(altimeter_height_m(world)[0])) < 0.05


@needs_firmware
def test_each_blimp_runs_its_own_firmware_instance():
    with World(3, seed=2, scenario="row", cameras=False, radio="ideal") as world:
        stations = [GroundStation(world, k) for k in (1, 2, 3)]
        fly(world, stations, 2.0)
        for k, gs in enumerate(stations, start=1):
            hb = gs.latest["HEARTBEAT"]
            assert hb.get_srcSystem() == k and hb.type == gs.dialect.MAV_TYPE_AIRSHIP
        # Arm only blimp 2: the other instances stay disarmed (separate globals).
        wait_until_armed(world, stations[1])
        fly(world, stations, 0.5)
        armed = [gs.latest["BLIMP_STATE"].armed for gs in stations]
        assert armed == [0, 1, 0]


@needs_firmware
def test_reboot_command_restarts_only_that_blimp():
    with World(2, seed=4, scenario="row", cameras=False, radio="ideal") as world:
        stations = [GroundStation(world, k) for k in (1, 2)]
        fly(world, stations, 3.0)
        d = stations[0].dialect
        before = [gs.latest["BLIMP_STATE"].time_boot_ms for gs in stations]
        stations[0].mav.command_long_send(1, 1, d.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0,
                                          1, 0, 0, 0, 0, 0, 0)
        fly(world, stations, 2.0)
        after = [gs.latest["BLIMP_STATE"].time_boot_ms for gs in stations]
        assert after[0] < before[0]        # blimp 1 booted again: its clock restarted
        assert after[1] > before[1]        # blimp 2 kept running
        assert world.fw[0].reboots_seen == 1 and world.fw[1].reboots_seen == 0


@needs_firmware
def test_silent_ground_station_raises_link_loss_failsafe():
    with World(1, seed=5, scenario="line", cameras=False, radio="wifi") as world:
        gs = GroundStation(world, 1)
        wait_until_armed(world, gs)
        fly(world, [gs], 1.0, lambda g: g.follower_setpoint(height_m=1.2))
        lost = gs.dialect.BLIMP_FAILSAFE_LINK_LOST

        def link_lost() -> bool:
            gs.pump()
            st = gs.latest.get("BLIMP_STATE")
            return st is not None and bool(st.failsafe & lost)

        # The ground station stops sending anything; the blimp keeps sending telemetry.
        took = wait_until(world, lambda: (world.run_until(world.time_us + 50_000), link_lost())[1],
                          timeout_s=10.0)
        assert 4.0 < took < 6.5            # FS_LINK_TIMEOUT = 5 s after the last message
        assert np.isfinite(world.af.p).all()


def operator(force_x_n=0.0, force_z_n=0.0, torque_z_nm=0.0):
    def send(gs):
        d = gs.dialect
        gs.mav.blimp_setpoint_send(0, gs.sysid, 1, d.BLIMP_SETPOINT_MODE_OPERATOR, force_x_n,
                                   force_z_n, torque_z_nm, 0.0, 0.0, 0)
    return send


@needs_firmware
@pytest.mark.parametrize("name,setpoint,check", [
    # Forward force: the blimp (heading north) moves north, body x forward.
    ("forward", operator(force_x_n=0.03), lambda w, p0, e0: w.af.p[0, 0] - p0[0] > 0.5),
    # Negative (up) vertical force in FRD: it climbs (world z decreases).
    ("climb", operator(force_z_n=-0.02), lambda w, p0, e0: p0[2] - w.af.p[0, 2] > 0.2),
    # Positive yaw torque turns the nose right (yaw increases).
    ("yaw right", operator(torque_z_nm=0.002), lambda w, p0, e0: w.euler_rad()[0, 2] - e0[2] > 0.5),
    ("yaw left", operator(torque_z_nm=-0.002),
     lambda w, p0, e0: w.euler_rad()[0, 2] - e0[2] < -0.5),
    # Follower pitch target, positive nose up: the onboard pitch loop gets there.
    ("pitch up", lambda gs: gs.follower_setpoint(height_m=1.0, pitch_rad=0.1),
     lambda w, p0, e0: 0.07 < w.euler_rad()[0, 1] < 0.13),
])
def test_setpoints_move_the_blimp_as_the_dialect_says(name, setpoint, check):
    # The sign conventions of blimp.xml, the firmware's mixer and the airframe's rotors agree.
    with World(1, seed=11, scenario="line", cameras=False, radio="ideal") as world:
        gs = GroundStation(world, 1)
        wait_until_armed(world, gs)
        p0, e0 = world.af.p[0].copy(), world.euler_rad()[0].copy()
        fly(world, [gs], 4.0, setpoint)
        assert check(world, p0, e0), name
