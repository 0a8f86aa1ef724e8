"""The simulated world (Python API): N blimps in a room, each with its own firmware instance,
sensors, nose camera and radio link, stepped in lockstep with integer-microsecond time so that the
same scenario and seed give bit-identical trajectories at any speed-up (DESIGN.md contract 5).
Order inside one physics step: firmware tick when due (battery, radio bytes delivered, sensors
sampled, fw_step, rotor commands and bytes collected), physics, collisions, cameras, truth log.
The ground station reaches blimp k through `link(k)` (radio) or `wired(k)` (trusted port).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitl import scenarios
from sitl.airframe import Airframes
from sitl.camera import Cameras
from sitl.firmware import (
    IN_ALT_NEW,
    IN_ALT_VALID,
    IN_BATTERY,
    IN_IMU_NEW,
    IN_RANGE,
    OUT_REBOOTS,
    OUT_ROTOR,
    OUT_TX_RADIO,
    SERIAL_RADIO,
    SERIAL_WIRED,
    FirmwareSet,
)
from sitl.frames import euler_to_quat, quat_to_euler
from sitl.log import TruthLog
from sitl.params import RADIO_PRESETS, RadioParams, SimParams
from sitl.radio import Channel, RadioLink
from sitl.room import Collision, Room
from sitl.sensors import Altimeter, Battery, Imu


class Pipe:
    """The ground station's end of one blimp's byte stream (MAVLink 2 bytes both ways).
    write() hands bytes to the link at the world's current time; read() returns what has
    arrived by then. Same bytes as the UDP endpoint of `blimp-sitl run`."""

    def __init__(self, world: World, uplink: Channel, downlink: Channel):
        self._world = world
        self._up = uplink
        self._down = downlink

    def write(self, data: bytes) -> int:
        self._up.send(self._world.time_us, bytes(data))
        return len(data)

    def read(self) -> bytes:
        return self._down.receive(self._world.time_us)


class World:
    """`World(n_blimps, seed, scenario)`; `step(dt_s)` advances the whole world in lockstep."""

    def __init__(self, n_blimps: int, seed: int = 0, scenario: str = "line",
                 params: SimParams | None = None, firmware: bool = True,
                 cameras: bool = True, radio: str | RadioParams | None = None,
                 log_path: str | Path | None = None, log_rate_hz: float = 50.0,
                 livery: str = "band", storage_root: Path | None = None,
                 start: scenarios.Start | None = None):
        if not 1 <= n_blimps <= 12:
            raise ValueError(f"n_blimps must be in 1..12 (identity table), got {n_blimps}")
        self.params = params or SimParams()
        if isinstance(radio, str):
            if radio not in RADIO_PRESETS:
                raise ValueError(f"unknown radio preset {radio!r}; known: {sorted(RADIO_PRESETS)}")
            radio = RADIO_PRESETS[radio]
        self.radio_params = radio or self.params.radio
        self.n = n_blimps
        self.seed = seed
        self.scenario = scenario
        self.sysids = list(range(1, n_blimps + 1))
        p = self.params
        root = np.random.SeedSequence(seed)
        s_scn, s_imu, s_alt, s_bat, s_cam, s_radio = (np.random.default_rng(s)
                                                      for s in root.spawn(6))
        self.dt_us = int(p.physics_dt_us)
        self.time_us = 0
        self._requested_us = 0.0
        self.af = Airframes(p.airframe, n_blimps)
        start = start if start is not None else scenarios.make(scenario, n_blimps, s_scn, p.room)
        self.af.p[:] = start.position_m
        self.af.q[:] = euler_to_quat(np.zeros(n_blimps), np.zeros(n_blimps), start.yaw_rad)
        self.af.sync()
        self.room = Room(p.room, n_blimps)
        self.imu = Imu(p.imu, n_blimps, s_imu)
        self.altimeter = Altimeter(p.altimeter, n_blimps, s_alt)
        self.battery = Battery(p.battery, n_blimps, s_bat)
        self.cameras = Cameras(p.camera, n_blimps, s_cam, self.sysids, livery) if cameras else None
        self.next_frame_us = 0
        self.frame_time_us = -1
        self.radios = [RadioLink(self.radio_params, r) for r in s_radio.spawn(n_blimps)]
        wired = RADIO_PRESETS["ideal"]
        self.wired_links = [RadioLink(wired, np.random.default_rng(0)) for _ in range(n_blimps)]
        self._pipes = [Pipe(self, r.uplink, r.downlink) for r in self.radios]
        self._wired_pipes = [Pipe(self, r.uplink, r.downlink) for r in self.wired_links]
        self.collisions: list[Collision] = []
        self.log = TruthLog(log_path, self) if log_path is not None else None
        self.log_period_us = int(round(1e6 / log_rate_hz))
        self.next_log_us = 0
        # Sensor schedules (integer microseconds).
        self._next_imu_us = 0
        self._next_alt_us = 0
        self._next_bat_us = 0
        self._bat_step_us = 0
        self._alt_time_us = 0
        self._bat_v = np.full(n_blimps, -1.0)
        self.fw: FirmwareSet | None = None
        self.fw_period_us = 10_000
        self.next_fw_us = 0
        if firmware:
            self.fw = FirmwareSet(n_blimps, storage_root)
            for k, inst in enumerate(self.fw.instances):
                inst.boot(0)
                if int(inst.get_param("SYSID")) != self.sysids[k]:
                    inst.set_param("SYSID", self.sysids[k])
                    if not inst.save_params():
                        raise RuntimeError(f"blimp {k + 1}: saving SYSID failed")
                    inst.reboot(0)
                inst.take(SERIAL_RADIO)       # boot-time messages before anyone listens
                inst.take(SERIAL_WIRED)
            self.fw_period_us = self.fw[0].period_us()

    # ---- ground-station side ----

    def link(self, k: int) -> Pipe:
        """Radio byte pipe of the blimp with system id k (1..N)."""
        return self._pipes[k - 1]

    def wired(self, k: int) -> Pipe:
        """Trusted wired byte pipe (serial port 1) of the blimp with system id k."""
        return self._wired_pipes[k - 1]

    def camera_frame(self, k: int) -> tuple[np.ndarray | None, int]:
        """(latest BGR frame of blimp k's camera, its time [us]). The array is reused for the
        next frame: copy it to keep it. None while the camera is stopped (`camera_fault`)."""
        if self.cameras is None:
            raise RuntimeError("this world was made with cameras=False")
        if self.cameras.faults.get(k - 1) == "stop":
            return None, self.frame_time_us
        return self.cameras.frames[k - 1], self.frame_time_us

    def camera_fault(self, k: int, mode: str | None) -> None:
        """Fault injection on blimp k's camera from the next frame on: "stop" (no frames:
        camera_frame gives None), "freeze" (the last image, byte for byte, at every frame time)
        or None (working again)."""
        if self.cameras is None:
            raise RuntimeError("this world was made with cameras=False")
        if k not in self.sysids:
            raise ValueError(f"no blimp with system id {k!r}; this world has 1..{self.n}")
        self.cameras.set_fault(k - 1, mode)

    def set_rotor_commands(self, k: int, cmd) -> None:
        """Open-loop rotor commands for blimp k (only without firmware: physics tests)."""
        if self.fw is not None:
            raise RuntimeError("the firmware drives the rotors in this world")
        c = self.af.rotor_cmd.copy()
        c[k - 1] = cmd
        self.af.set_commands(c)

    def reboot(self, k: int) -> None:
        """Fault injection: blimp k's firmware restarts now, as after a brown-out or a watchdog
        reset in flight. RAM state is lost (estimator, setpoint, arming, serial buffers, the
        signing stream table); storage is kept (parameters, the signing key and its stored
        timestamp). The rotors stop at once (their commands go to zero; the props spin down
        with their lag), the board clock restarts at 0, and the blimp comes up disarmed and
        sends its boot-time messages (HEARTBEAT, BLIMP_STATE with time_boot_ms from 0, any
        STATUSTEXT of the parameter load) from its next tick."""
        if self.fw is None:
            raise RuntimeError("this world was made with firmware=False: nothing to reboot")
        if k not in self.sysids:
            raise ValueError(f"no blimp with system id {k!r}; this world has "
                             f"{self.sysids[0]}..{self.sysids[-1]}")
        self.fw[k - 1].reboot(self.time_us)
        self.af.rotor_cmd[k - 1] = 0.0

    # ---- ground truth (never read by the control path) ----

    def height_m(self) -> np.ndarray:
        """(N,) CB height above the floor."""
        return -self.af.p[:, 2]

    def euler_rad(self) -> np.ndarray:
        return quat_to_euler(self.af.q)

    def pose(self, k: int) -> dict:
        i = k - 1
        af = self.af
        roll, pitch, yaw = quat_to_euler(af.q[i]).tolist()
        return {"position_m": af.p[i].copy(), "roll_rad": roll, "pitch_rad": pitch,
                "yaw_rad": yaw,
                # blimp i's row of af.velocity_world() (matmul computes each row alike)
                "velocity_m_s": (af.rot[i] @ af.nu[i, :3, None])[:, 0],
                "rate_rad_s": af.w[i].copy()}

    # ---- stepping ----

    def step(self, dt_s: float) -> None:
        """Advance by dt_s in whole physics steps; what does not fill a step is carried over to
        the next call, so many small steps add up to the right time."""
        if not dt_s >= 0.0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s}")
        if self.time_us > self._requested_us + self.dt_us / 2:     # run_until moved on
            self._requested_us = float(self.time_us)
        self._requested_us += dt_s * 1e6
        while self.time_us + self.dt_us / 2 <= self._requested_us:
            self._physics_step()

    def run_until(self, time_us: int) -> None:
        while self.time_us < time_us:
            self._physics_step()

    def _physics_step(self) -> None:
        now = self.time_us
        if self.fw is not None and now >= self.next_fw_us:
            self._firmware_tick(now)
            self.next_fw_us += self.fw_period_us
        elif self.fw is None:
            self.battery.step(self.af, self.dt_us * 1e-6)
        dt_s = self.dt_us * 1e-6
        self.af.step(dt_s)
        self.time_us = now = now + self.dt_us
        events = self.room.resolve(self.af, now)
        if events:
            self.collisions.extend(events)
            if self.log is not None:
                self.log.collisions(events)
        if self.cameras is not None and now >= self.next_frame_us:
            self.cameras.render(self.af.p, self.af.rot)
            self.frame_time_us = now
            self.next_frame_us += self.cameras.period_us
        if self.log is not None and now >= self.next_log_us:
            self.log.poses(now)
            self.next_log_us += self.log_period_us

    def _firmware_tick(self, now: int) -> None:
        imu_new = now >= self._next_imu_us
        if imu_new:
            gyro, accel = self.imu.sample(self.af)
            while self._next_imu_us <= now:
                self._next_imu_us += self.imu.period_us
        alt_new = now >= self._next_alt_us
        if alt_new:
            rng, valid = self.altimeter.sample(self.af)
            self._alt_time_us = now
            while self._next_alt_us <= now:
                self._next_alt_us += self.altimeter.period_us
        self.battery.step(self.af, (now - self._bat_step_us) * 1e-6)
        self._bat_step_us = now
        if now >= self._next_bat_us:
            self._bat_v = self.battery.sample()
            while self._next_bat_us <= now:
                self._next_bat_us += self.battery.period_us
        # every blimp's inputs at once (rows of one float32 array; a sample that is not new
        # leaves the last one in place, as the board expects)
        x = self.fw.inputs
        x[:, IN_IMU_NEW] = imu_new
        if imu_new:
            x[:, 0:3] = gyro
            x[:, 3:6] = accel
        x[:, IN_ALT_NEW] = alt_new
        if alt_new:
            x[:, IN_RANGE] = rng
            x[:, IN_ALT_VALID] = valid
        x[:, IN_BATTERY] = self._bat_v
        alt_time_us = self._alt_time_us
        for k, inst in enumerate(self.fw.instances):
            data = self.radios[k].uplink.receive(now)
            if data:
                inst.inject(SERIAL_RADIO, data)
            data = self.wired_links[k].uplink.receive(now)
            if data:
                inst.inject(SERIAL_WIRED, data)
            inst.step(now, now, alt_time_us)
        out = self.fw.outputs
        self.af.rotor_cmd[:] = out[:, OUT_ROTOR:OUT_ROTOR + 4]   # the board clamped them
        for k, (tx_radio, tx_wired, reboots) in enumerate(
                out[:, OUT_TX_RADIO:OUT_REBOOTS + 1].tolist()):
            inst = self.fw.instances[k]
            if tx_radio > 0:
                self.radios[k].downlink.send(now, inst.take(SERIAL_RADIO))
            if tx_wired > 0:
                self.wired_links[k].downlink.send(now, inst.take(SERIAL_WIRED))
            if int(reboots) > inst.reboots_seen:
                inst.reboots_seen = int(reboots)
                inst.reboot(now)
        self.fw_period_us = self.fw[0].period_us()

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None
        if self.fw is not None:
            self.fw.close()
            self.fw = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

