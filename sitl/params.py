"""Typed configuration of the simulator: airframe, room, sensors, camera, radio. Defaults describe
a plausible indoor blimp (envelope 0.8 m x 0.4 m, neutrally buoyant with helium, a 28 g gondola
below it); docs/sitl.md says where each number comes from. SI units, radians, body FRD with the
origin at the centre of buoyancy (the envelope's centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

AIR_DENSITY_KG_M3 = 1.2  # indoor air at about 20 C, sea level


@dataclass(frozen=True)
class Rotor:
    """One rotor: where it sits, which way a positive command pushes, and its limits."""
    position_m: tuple[float, float, float]   # [m] body FRD, from the centre of buoyancy
    direction: tuple[float, float, float]    # unit vector, body FRD, thrust for a positive command
    thrust_max_n: float = 0.06               # [N] at command +1 (about 6 gram-force)
    reverse_ratio: float = 1.0               # thrust at -1 as a fraction of thrust_max_n
    time_constant_s: float = 0.08            # first-order lag of the thrust


def default_rotors() -> tuple[Rotor, ...]:
    """Firmware order (hal/rotors.h): left, right (horizontal, forward), front, rear (vertical, up).
    The arms and the 0.06 N maximum match the firmware's default mixer (firmware/lib/mixer.h).
    The horizontal pair sits on the gondola 0.23 m below the centre of buoyancy, under the centre
    of gravity, so forward thrust pitches the nose up (the coupling of paper eq 4)."""
    return (Rotor((0.0, -0.15, 0.23), (1.0, 0.0, 0.0)),
            Rotor((0.0, 0.15, 0.23), (1.0, 0.0, 0.0)),
            Rotor((0.25, 0.0, 0.23), (0.0, 0.0, -1.0)),
            Rotor((-0.25, 0.0, 0.23), (0.0, 0.0, -1.0)))


@dataclass(frozen=True)
class AirframeParams:
    """6-DOF rigid body with added mass; origin at the centre of buoyancy (CB), body FRD."""
    envelope_length_m: float = 0.8
    envelope_diameter_m: float = 0.4
    air_density_kg_m3: float = AIR_DENSITY_KG_M3
    # Total mass (envelope, helium, gondola). None: equal to the displaced air, i.e. neutral.
    mass_kg: float | None = None
    # Weight minus buoyancy [N]: > 0 sinks, < 0 rises. A real blimp is trimmed to a few mN.
    trim_offset_n: float = 0.0
    cg_below_cb_m: float = 0.08           # [m] centre of gravity below the CB (body +z)
    # Rigid-body inertia about the CB [kg m^2] (envelope + helium as a shell-weighted ellipsoid,
    # gondola as a 28 g mass 0.23 m below): see docs/sitl.md.
    inertia_kg_m2: tuple[float, float, float] = (0.00274, 0.00471, 0.00323)
    # Added-mass factors of a prolate spheroid with a/b = 2 (Lamb): surge, sway/heave, rotation.
    added_mass_k1: float = 0.210
    added_mass_k2: float = 0.704
    added_inertia_k: float = 0.240
    # Drag: force = -(linear * v + quadratic * |v| * v) per body axis [surge, sway, heave,
    # roll, pitch, yaw]; linear in N/(m/s) and N.m/(rad/s), quadratic = 0.5 rho Cd A.
    drag_linear: tuple[float, ...] = (0.010, 0.030, 0.030, 0.0006, 0.0006, 0.0010)
    drag_quadratic: tuple[float, ...] = (0.0377, 0.151, 0.151, 0.0001, 0.0031, 0.0031)
    # Tail fins (two vertical, two horizontal, 0.2 m x 0.2 m each, at x = -0.38 m): side force
    # -k |u| v_local per plane, k = 0.5 rho CL_alpha A (CL_alpha ~ 3 /rad, A = 0.08 m^2 per
    # plane). They make straight flight directionally stable against the hull's Munk moment.
    fin_x_m: float = -0.38
    fin_k_n_s2_m2: float = 0.144
    rotors: tuple[Rotor, ...] = field(default_factory=default_rotors)
    # Contact points for the room: the gondola's lowest point [m] body FRD.
    gondola_bottom_m: tuple[float, float, float] = (0.0, 0.0, 0.26)
    restitution: float = 0.3               # normal velocity kept (reversed) at a collision

    @property
    def semi_axes_m(self) -> tuple[float, float, float]:
        return (self.envelope_length_m / 2, self.envelope_diameter_m / 2,
                self.envelope_diameter_m / 2)

    @property
    def volume_m3(self) -> float:
        a, b, c = self.semi_axes_m
        return 4.0 / 3.0 * math.pi * a * b * c

    @property
    def displaced_mass_kg(self) -> float:
        return self.air_density_kg_m3 * self.volume_m3

    @property
    def total_mass_kg(self) -> float:
        return self.displaced_mass_kg if self.mass_kg is None else self.mass_kg

    @property
    def added_mass_kg(self) -> tuple[float, float, float]:
        md = self.displaced_mass_kg
        return (self.added_mass_k1 * md, self.added_mass_k2 * md, self.added_mass_k2 * md)

    @property
    def added_inertia_kg_m2(self) -> tuple[float, float, float]:
        a, b, _ = self.semi_axes_m
        i_disp = self.displaced_mass_kg * (a * a + b * b) / 5.0
        return (0.0, self.added_inertia_k * i_disp, self.added_inertia_k * i_disp)


@dataclass(frozen=True)
class RoomParams:
    """A box room: floor at z = 0, ceiling at z = -height, walls at x in [0, length], y in
    [0, width] (world NED, origin at a floor corner)."""
    length_m: float = 12.0
    width_m: float = 8.0
    height_m: float = 3.0


# The rooms a run or an experiment can name (`--room`). "lab" is the default, the size of the
# room of the paper's experiment; "hall" is a sports hall with room for twenty blimps.
ROOM_PRESETS: dict[str, RoomParams] = {
    "lab": RoomParams(),
    "hall": RoomParams(length_m=30.0, width_m=20.0, height_m=6.0),
}


def room_preset(name: str) -> RoomParams:
    """The room called `name` (ROOM_PRESETS); a ValueError that lists the known ones else."""
    if name not in ROOM_PRESETS:
        raise ValueError(f"unknown room {name!r}; known: {', '.join(sorted(ROOM_PRESETS))}")
    return ROOM_PRESETS[name]


@dataclass(frozen=True)
class ImuParams:
    """MPU-6000-class IMU in the gondola."""
    rate_hz: float = 200.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.22)
    gyro_noise_rad_s: float = 0.003        # [rad/s] 1-sigma white noise per sample
    gyro_bias_rad_s: float = 0.005         # [rad/s] 1-sigma turn-on bias per axis (per seed)
    accel_noise_m_s2: float = 0.05         # [m/s^2] 1-sigma white noise per sample
    accel_bias_m_s2: float = 0.04          # [m/s^2] 1-sigma turn-on bias per axis


@dataclass(frozen=True)
class AltimeterParams:
    """VL53L1X-class laser range finder at the gondola's bottom, looking along body +z."""
    rate_hz: float = 50.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.26)
    range_min_m: float = 0.04
    range_max_m: float = 4.0
    noise_m: float = 0.003                 # [m] 1-sigma noise floor
    noise_per_m: float = 0.004             # 1-sigma noise growing with range [m per m]


@dataclass(frozen=True)
class BatteryParams:
    """1S LiPo: open-circuit voltage by state of charge, internal resistance, rotor current."""
    capacity_ah: float = 0.35
    initial_soc: float = 1.0
    internal_resistance_ohm: float = 0.15
    idle_current_a: float = 0.15           # electronics, camera, radio
    rotor_current_a: float = 0.6           # [A] per rotor at full thrust (|cmd|^1.5 law)
    rate_hz: float = 10.0
    noise_v: float = 0.005
    # (state of charge, open-circuit voltage [V]) points, linearly interpolated.
    ocv_table: tuple[tuple[float, float], ...] = ((0.0, 3.30), (0.05, 3.45), (0.2, 3.65),
                                                  (0.5, 3.80), (0.8, 3.95), (1.0, 4.20))


@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera at the nose looking along body x (camera z = body x)."""
    width_px: int = 320
    height_px: int = 240
    hfov_rad: float = math.radians(70.0)
    fps: float = 30.0
    position_m: tuple[float, float, float] = (0.41, 0.0, 0.0)
    noise_sigma: float = 3.0               # image noise, 1-sigma in 8-bit levels
    near_m: float = 0.05                   # nothing nearer than this is drawn
    wall_bgr: tuple[int, int, int] = (200, 205, 210)
    floor_bgr: tuple[int, int, int] = (70, 90, 110)
    aruco: bool = False                    # draw an ArUco marker (id = sysid) on each band
    # Lens distortion, OpenCV's model and order (k1, k2, p1, p2, k3) on the pinhole of hfov_rad
    # (which then is not the real field of view); () or zeros: an ideal pinhole
    distortion: tuple[float, ...] = ()

    @property
    def focal_px(self) -> float:
        return self.width_px / 2.0 / math.tan(self.hfov_rad / 2.0)

    @property
    def distorted(self) -> bool:
        return any(c != 0.0 for c in self.distortion)


# Lenses (`blimp-sitl run --lens`, `blimp-sitl chessboard --lens`): "pinhole" is the default
# camera; "wide120" a cheap wide-angle Wi-Fi camera's: f = 234 px on 640 x 480 (a 107.6 deg
# pinhole) with barrel distortion k1 = -0.12, k2 = 0.015, 121 deg across the image's middle
# row, the image's edge 95 px inside where the pinhole would put it (docs/sitl.md). (At 320 x
# 240 a blimp 3 m away is 16 px tall: the range was 7.4 % off at worst, calibrated.)
LENS_PRESETS: dict[str, dict] = {
    "pinhole": {},
    "wide120": {"width_px": 640, "height_px": 480, "hfov_rad": 2.0 * math.atan(320.0 / 234.0),
                "distortion": (-0.12, 0.015, 0.0, 0.0, 0.0)},
}


def lens_preset(name: str, camera: CameraParams | None = None) -> CameraParams:
    """`camera` (default CameraParams()) with the lens called `name` (LENS_PRESETS)."""
    if name not in LENS_PRESETS:
        raise ValueError(f"unknown lens {name!r}; known: {', '.join(sorted(LENS_PRESETS))}")
    return replace(camera or CameraParams(), **LENS_PRESETS[name])


@dataclass(frozen=True)
class RadioParams:
    """One link between the ground station and a blimp (each direction independent)."""
    name: str = "ideal"
    bytes_per_s: float = math.inf          # air rate after framing
    latency_s: float = 0.0
    jitter_s: float = 0.0                  # uniform extra delay in [0, jitter]
    loss: float = 0.0                      # probability that one frame is lost
    frame_bytes: int = 1 << 20             # a write is split into frames of at most this size
    buffer_bytes: int = 1 << 20            # bytes waiting to be sent beyond this are dropped


RADIO_PRESETS: dict[str, RadioParams] = {
    # Ideal: every byte, at once (unit tests of the protocol).
    "ideal": RadioParams(),
    # SiK-style 433/915 MHz telemetry radio at 57600 baud 8N1: 5760 bytes/s, 252-byte air frames.
    "telemetry57600": RadioParams("telemetry57600", bytes_per_s=5760.0, latency_s=0.020,
                                  jitter_s=0.010, loss=0.01, frame_bytes=252,
                                  buffer_bytes=2048),
    # ESP32-class Wi-Fi: UDP datagrams, a few ms of latency, occasional loss.
    "wifi": RadioParams("wifi", bytes_per_s=2.0e6, latency_s=0.004, jitter_s=0.003, loss=0.005,
                        frame_bytes=1472, buffer_bytes=65536),
}


@dataclass(frozen=True)
class SimParams:
    """Everything a World needs besides its scenario and seed."""
    airframe: AirframeParams = field(default_factory=AirframeParams)
    room: RoomParams = field(default_factory=RoomParams)
    imu: ImuParams = field(default_factory=ImuParams)
    altimeter: AltimeterParams = field(default_factory=AltimeterParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    camera: CameraParams = field(default_factory=CameraParams)
    radio: RadioParams = field(default_factory=lambda: RADIO_PRESETS["wifi"])
    physics_dt_us: int = 2500              # physics step [us]; divides the firmware period
