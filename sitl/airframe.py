"""6-DOF dynamics of N blimps at once (numpy, stacked over blimps): rigid body with added mass in
Kirchhoff form about the centre of buoyancy, gravity at the centre of gravity (below the CB, so the
hull swings like a pendulum), buoyancy at the CB, linear + quadratic drag, rotor thrust with a
first-order lag and saturation. Forward thrust acts below the CG, so it couples into pitch (the
coupling paper eq (4) relies on). Semi-implicit Euler with the exact quaternion exponential.
"""

from __future__ import annotations

import numpy as np

from sitl.frames import GRAVITY_M_S2, quat_integrate, quat_to_rotmat
from sitl.params import AirframeParams


def _skew(r) -> np.ndarray:
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def mass_matrix(p: AirframeParams) -> np.ndarray:
    """Generalised 6x6 mass matrix about the CB (rigid body with CG offset + added mass)."""
    m = p.total_mass_kg
    r_g = np.array([0.0, 0.0, p.cg_below_cb_m])
    mm = np.zeros((6, 6))
    mm[:3, :3] = np.diag(m + np.array(p.added_mass_kg))
    mm[:3, 3:] = -m * _skew(r_g)
    mm[3:, :3] = m * _skew(r_g)
    mm[3:, 3:] = np.diag(np.array(p.inertia_kg_m2) + np.array(p.added_inertia_kg_m2))
    return mm


def rotor_matrix(p: AirframeParams) -> np.ndarray:
    """(6, 4): generalised body force [F; M] per newton of thrust of each rotor."""
    cols = []
    for rotor in p.rotors:
        d = np.array(rotor.direction, float)
        r = np.array(rotor.position_m, float)
        cols.append(np.concatenate([d, np.cross(r, d)]))
    return np.array(cols).T


class Airframes:
    """State of N blimps: position p (N,3) [m] world NED of the CB, attitude q (N,4), body
    velocity v (N,3) [m/s], body rate w (N,3) [rad/s], rotor thrust state (N,4) in [-1, 1]."""

    def __init__(self, params: AirframeParams, n: int):
        self.params = params
        self.n = n
        self.mass = mass_matrix(params)
        self.mass_inv = np.linalg.inv(self.mass)
        self.b_rotor = rotor_matrix(params)
        self.thrust_max = np.array([r.thrust_max_n for r in params.rotors])
        self.reverse = np.array([r.reverse_ratio for r in params.rotors])
        self.tau_rotor = np.array([r.time_constant_s for r in params.rotors])
        self.m = params.total_mass_kg
        self.r_g = np.array([0.0, 0.0, params.cg_below_cb_m])
        self.d_lin = np.array(params.drag_linear)
        self.d_quad = np.array(params.drag_quadratic)
        self.trim_n = np.full(n, params.trim_offset_n)
        self.p = np.zeros((n, 3))
        self.q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.v = np.zeros((n, 3))
        self.w = np.zeros((n, 3))
        self.rotor_state = np.zeros((n, 4))
        self.rotor_cmd = np.zeros((n, 4))
        self.nu_dot = np.zeros((n, 6))       # last generalised acceleration (for the IMU)
        self.rot = quat_to_rotmat(self.q)    # body-to-world matrices of the current state

    def set_commands(self, cmd: np.ndarray) -> None:
        """Rotor commands (N, 4) in [-1, 1]; NaN becomes 0, the rest is clamped (saturation)."""
        c = np.nan_to_num(np.asarray(cmd, float), nan=0.0, posinf=1.0, neginf=-1.0)
        self.rotor_cmd[:] = np.clip(c, -1.0, 1.0)

    def thrust_n(self) -> np.ndarray:
        """(N, 4) rotor thrust [N] from the lagged state (reverse thrust may be weaker)."""
        s = self.rotor_state
        return np.where(s >= 0.0, s, s * self.reverse) * self.thrust_max

    def generalised_force(self) -> np.ndarray:
        """(N, 6) body force and moment about the CB: gravity, buoyancy, drag, rotors."""
        g_body = self.rot[:, 2, :]                       # world down in body axes = R^T e_z
        weight = self.m * GRAVITY_M_S2
        buoyancy = weight - self.trim_n                  # upward, at the CB: no moment
        f = (weight - buoyancy)[:, None] * g_body
        moment = np.cross(self.r_g, weight * g_body)
        nu = np.concatenate([self.v, self.w], axis=1)
        drag = self.d_lin * nu + self.d_quad * np.abs(nu) * nu
        rotor = self.thrust_n() @ self.b_rotor.T
        return np.concatenate([f, moment], axis=1) - drag + rotor

    def step(self, dt_s: float) -> None:
        """Advance every blimp by dt: rotor lag, Kirchhoff equations, pose integration."""
        alpha = 1.0 - np.exp(-dt_s / self.tau_rotor)
        self.rotor_state += alpha * (self.rotor_cmd - self.rotor_state)
        nu = np.concatenate([self.v, self.w], axis=1)
        h = nu @ self.mass.T                              # generalised momentum [P; L]
        lin, ang = h[:, :3], h[:, 3:]
        gyro = np.concatenate([np.cross(self.w, lin),
                               np.cross(self.w, ang) + np.cross(self.v, lin)], axis=1)
        self.nu_dot = (self.generalised_force() - gyro) @ self.mass_inv.T
        self.v = self.v + self.nu_dot[:, :3] * dt_s
        self.w = self.w + self.nu_dot[:, 3:] * dt_s
        self.p = self.p + np.einsum("nij,nj->ni", self.rot, self.v) * dt_s
        self.q = quat_integrate(self.q, self.w, dt_s)
        self.rot = quat_to_rotmat(self.q)

    def sync(self) -> None:
        """Recompute derived state after p/q/v/w were set from outside (scenarios, collisions)."""
        self.q = self.q / np.linalg.norm(self.q, axis=1, keepdims=True)
        self.rot = quat_to_rotmat(self.q)

    def velocity_world(self) -> np.ndarray:
        return np.einsum("nij,nj->ni", self.rot, self.v)

    def point_world(self, r_body) -> np.ndarray:
        """(N, 3) world position of a body-fixed point."""
        return self.p + np.einsum("nij,j->ni", self.rot, np.asarray(r_body, float))

    def specific_force_at(self, r_body) -> np.ndarray:
        """(N, 3) specific force [m/s^2] body FRD felt at a body-fixed point (what an
        accelerometer there reads): inertial acceleration minus gravity, in body axes."""
        r = np.asarray(r_body, float)
        v_dot, w_dot = self.nu_dot[:, :3], self.nu_dot[:, 3:]
        acc = (v_dot + np.cross(self.w, self.v) + np.cross(w_dot, r)
               + np.cross(self.w, np.cross(self.w, r)))
        return acc - GRAVITY_M_S2 * self.rot[:, 2, :]
