"""Hardware-in-the-loop: the flashed image in QEMU (tools/flash/qemu.py) flying simulated airframes
of sitl/ (a World without its host firmware) in real time. Per board and tick: sitl's IMU and
laser altimeter go to the board as HIL_SENSOR and DISTANCE_SENSOR (MAVLink common.xml) on its
wired USART; the rotor commands it sends back as HIL_ACTUATOR_CONTROLS drive its airframe. About
3.5 KiB/s towards each board, within the ~10 KiB/s QEMU's USART takes in.
  HilBridge  one board: physics stepped up to the board's own clock (the time_usec of its latest
             HIL_ACTUATOR_CONTROLS; QEMU's guest clock runs at 0.85-0.95 of the wall clock)
  run_swarm  N boards (each its SYSID preloaded in flash), physics on the wall clock, each
             board's radio USART on UDP port base+k, like blimp-sitl's own blimps
             (`blimp-flash hil`)."""

from __future__ import annotations

import socket
import sys
import time

import numpy as np

from tools.flash import storage
from tools.flash.qemu import IMAGE, QemuBlimp, qemu_missing_reason

HIL_PORT = 1         # USART2, the wired link: the simulator sits where a bench cable would
GCS_PORT = 0         # USART1, the radio: heartbeats, arming, setpoints


class HilLink:
    """The HIL exchange of one board with airframe k (1-based) of a world."""

    def __init__(self, board: QemuBlimp, world, k: int = 1, range_every: int = 2) -> None:
        self.board, self.world, self.k = board, world, k
        self.d = board.dialect
        self.range_every = range_every
        self.ticks = 0
        self.actuator_msgs = 0
        self.guest_us: int | None = None          # board time of the latest actuator message
        self._t0 = time.monotonic()
        alt = world.params.altimeter
        self._range_cm = (int(alt.range_min_m * 100), int(alt.range_max_m * 100))

    def take_actuators(self) -> None:
        for m in self.board.poll(HIL_PORT):
            if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.world.set_rotor_commands(self.k, np.array(m.controls[:4], dtype=float))
                self.actuator_msgs += 1
                self.guest_us = m.time_usec

    def send_sensors(self, gyro: np.ndarray, accel: np.ndarray, rng, valid) -> None:
        """gyro, accel: this airframe's sample; rng, valid: its altimeter (None: not this tick)."""
        b, d = self.board, self.d
        mav = b.mavs[HIL_PORT]
        t_us = int((time.monotonic() - self._t0) * 1e6)
        g, a = gyro, accel
        b.send(mav.hil_sensor_encode(t_us, float(a[0]), float(a[1]), float(a[2]), float(g[0]),
                                     float(g[1]), float(g[2]), 0, 0, 0, 0, 0, 0, 0,
                                     0b111111), HIL_PORT)
        if rng is not None and self.ticks % self.range_every == 0:
            cm = int(round(float(rng) * 100))
            lo, hi = self._range_cm
            b.send(mav.distance_sensor_encode(t_us // 1000, lo, hi, min(max(cm, 0), 0xFFFF),
                                              d.MAV_DISTANCE_SENSOR_LASER, 0,
                                              d.MAV_SENSOR_ROTATION_PITCH_270, 0,
                                              signal_quality=100 if valid else 1), HIL_PORT)
        self.ticks += 1


class HilBridge:
    """One board flying airframe 1 of world; a ground station of its own on the radio port."""

    def __init__(self, board: QemuBlimp, world, sensor_hz: float = 50.0,
                 range_hz: float = 25.0) -> None:
        self.board, self.world = board, world
        self.d = board.dialect
        self.sensor_period_s = 1.0 / sensor_hz
        self.link = HilLink(board, world, 1, max(1, round(sensor_hz / range_hz)))
        self.latest: dict = {}
        self._t0 = time.monotonic()
        self._next_hb = 0.0
        self._seq = 0
        self._guest_base: tuple[int, int] | None = None   # (board time, world time) at HIL start

    @property
    def actuator_msgs(self) -> int:
        return self.link.actuator_msgs

    @property
    def ticks(self) -> int:
        return self.link.ticks

    # ---- ground station (port 0) ----
    def arm(self) -> None:
        m = self.board.mavs[GCS_PORT]
        self.board.send(m.command_long_encode(1, 1, self.d.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              1, 0, 0, 0, 0, 0, 0), GCS_PORT)

    def follower_setpoint(self, height_m: float) -> None:
        m = self.board.mavs[GCS_PORT]
        self._seq = (self._seq + 1) & 0xFFFF
        t_ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        self.board.send(m.blimp_setpoint_encode(t_ms, 1, 1, self.d.BLIMP_SETPOINT_MODE_FOLLOWER,
                                                0.0, 0.0, 0.0, 0.0, height_m, self._seq), GCS_PORT)

    def altimeter_height_m(self) -> float:
        w = self.world
        return float(-w.af.point_world(w.params.altimeter.position_m)[0, 2])

    # ---- one tick ----
    def _tick(self, dt_s: float) -> None:
        w = self.world
        self.link.take_actuators()
        for m in self.board.poll(GCS_PORT):
            self.latest[m.get_type()] = m
        guest = self.link.guest_us
        if guest is None:
            w.step(dt_s)
        else:                              # physics follows the board's clock
            if self._guest_base is None:
                self._guest_base = (guest, w.time_us)
            target_us = self._guest_base[1] + guest - self._guest_base[0]
            if target_us > w.time_us:
                w.run_until(target_us)
        gyro, accel = w.imu.sample(w.af)
        rng, valid = w.altimeter.sample(w.af)
        self.link.send_sensors(gyro[0], accel[0], rng[0], bool(valid[0]))

    def run(self, seconds: float, setpoint=None, setpoint_hz: float = 10.0, on_tick=None) -> None:
        """Fly for seconds of wall-clock time: sensors at sensor_hz, a GCS heartbeat at 1 Hz,
        setpoint(self) at setpoint_hz, on_tick(self) after each tick."""
        end = time.monotonic() + seconds
        last = time.monotonic()
        every = max(1, round((1.0 / setpoint_hz) / self.sensor_period_s))
        k = 0
        while True:
            now = time.monotonic()
            if now >= end:
                return
            if now >= self._next_hb:
                m = self.board.mavs[GCS_PORT]
                hb = m.heartbeat_encode(self.d.MAV_TYPE_GCS, self.d.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.board.send(hb, GCS_PORT)
                self._next_hb = now + 1.0
            if setpoint is not None and k % every == 0:
                setpoint(self)
            step_s = self.world.dt_us * 1e-6
            n = max(1, int((now - last) / step_s))
            self._tick(n * step_s)
            last += n * step_s
            if on_tick is not None:
                on_tick(self)
            k += 1
            time.sleep(max(0.0, last + self.sensor_period_s - time.monotonic()))


def run_swarm(n: int, seed: int = 0, scenario: str = "line", host: str = "127.0.0.1",
              mavlink_base: int = 14560, duration_s: float = float("inf"),
              sensor_hz: float = 50.0, out=sys.stdout) -> int:
    """N QEMU boards flying N airframes; blimp k's radio USART on UDP host:mavlink_base+k (the
    first datagram from a ground station names the peer, as blimp-sitl's own endpoints do)."""
    from sitl.world import World

    missing = qemu_missing_reason()
    if missing or not IMAGE.exists():
        print(f"blimp-flash hil: {missing or f'no image at {IMAGE}: run `make firmware`'}",
              file=sys.stderr)
        return 1
    boards: list[QemuBlimp] = []
    socks: list[socket.socket] = []
    try:
        world = World(n, seed=seed, scenario=scenario, firmware=False, cameras=False)
    except TypeError:   # an older World signature
        world = World(n, seed=seed, scenario=scenario, firmware=False)
    try:
        for k in range(1, n + 1):
            flash = storage.record(1, [storage.params_block({"SYSID": k})]) + storage.blank()
            boards.append(QemuBlimp(storage=flash))
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, mavlink_base + k))
            s.setblocking(False)
            socks.append(s)
        links = [HilLink(b, world, k + 1, max(1, round(sensor_hz / 25.0)))
                 for k, b in enumerate(boards)]
        peers: list[tuple | None] = [None] * n
        print(f"blimp-flash hil: {n} STM32F405 images in QEMU (HIL), scenario {scenario}, "
              f"seed {seed}", file=out, flush=True)
        for k in range(1, n + 1):
            print(f"  blimp {k}: mavlink udp:{host}:{mavlink_base + k} (sysid {k})", file=out,
                  flush=True)
        period = 1.0 / sensor_hz
        start = last = time.monotonic()
        step_s = world.dt_us * 1e-6
        while time.monotonic() - start < duration_s:
            for i, (b, s) in enumerate(zip(boards, socks, strict=True)):
                while True:                                   # ground station -> board
                    try:
                        data, addr = s.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        break
                    peers[i] = addr
                    b.send_raw(data, GCS_PORT)
                data = b.recv_raw(GCS_PORT)                   # board -> ground station
                if data and peers[i] is not None:
                    for off in range(0, len(data), 1400):
                        try:
                            s.sendto(data[off:off + 1400], peers[i])
                        except OSError:
                            break
                links[i].take_actuators()
            now = time.monotonic()
            steps = int((now - last) / step_s)
            if steps:
                world.step(steps * step_s)
                last += steps * step_s
            gyro, accel = world.imu.sample(world.af)
            rng, valid = world.altimeter.sample(world.af)
            for i, link in enumerate(links):
                link.send_sensors(gyro[i], accel[i], rng[i], bool(valid[i]))
            time.sleep(max(0.0, period - (time.monotonic() - now)))
    except KeyboardInterrupt:
        pass
    finally:
        for s in socks:
            s.close()
        for b in boards:
            b.close()
        world.close()
    return 0
