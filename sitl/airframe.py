"""6-DOF dynamics of N blimps at once (numpy, stacked over blimps): rigid body with added mass in
Kirchhoff form about the centre of buoyancy, gravity at the centre of gravity (below the CB, so the
hull swings like a pendulum), buoyancy at the CB, linear + quadratic drag, tail fins, rotor thrust
with a first-order lag and saturation. Forward thrust acts below the CG, so it couples into pitch
(the coupling paper eq (4) relies on). Semi-implicit Euler; quaternion attitude.
"""

from __future__ import annotations

import numpy as np

from sitl.frames import GRAVITY_M_S2, cross, quat_integrate, quat_to_rotmat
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
    velocity nu = [v, w] (N,6) ([m/s], [rad/s], body FRD), rotor thrust state (N,4) in [-1, 1].
    `v` and `w` are views into `nu`."""

    def __init__(self, params: AirframeParams, n: int):
        self.params = params
        self.n = n
        self.mass = mass_matrix(params)
        self.mass_inv_t = np.linalg.inv(self.mass).T.copy()
        self.mass_t = self.mass.T.copy()
        self.b_rotor_t = rotor_matrix(params).T.copy()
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
        self.nu = np.zeros((n, 6))
        self.rotor_state = np.zeros((n, 4))
        self.rotor_cmd = np.zeros((n, 4))
        self.nu_dot = np.zeros((n, 6))       # last generalised acceleration (for the IMU)
        self.rot = quat_to_rotmat(self.q)    # body-to-world matrices of the current state
        self._alpha_dt = None
        self._alpha = None
        self._build_tables()

    @property
    def v(self) -> np.ndarray:
        return self.nu[:, :3]

    @v.setter
    def v(self, value) -> None:
        self.nu[:, :3] = value

    @property
    def w(self) -> np.ndarray:
        return self.nu[:, 3:]

    @w.setter
    def w(self, value) -> None:
        self.nu[:, 3:] = value

    def set_commands(self, cmd: np.ndarray) -> None:
        """Rotor commands (N, 4) in [-1, 1]; NaN becomes 0, the rest is clamped (saturation)."""
        c = np.nan_to_num(np.asarray(cmd, float), nan=0.0, posinf=1.0, neginf=-1.0)
        self.rotor_cmd[:] = np.clip(c, -1.0, 1.0)

    def thrust_n(self) -> np.ndarray:
        """(N, 4) rotor thrust [N] from the lagged state (reverse thrust may be weaker)."""
        s = self.rotor_state
        return np.where(s >= 0.0, s, s * self.reverse) * self.thrust_max

    def _gyro_bilinear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The Kirchhoff terms [w x P; w x L + v x P] as a bilinear form: x supplies (v, w),
        y the momentum [P; L] = M y."""
        h = self.mass @ y
        return np.concatenate([np.cross(x[3:], h[:3]),
                               np.cross(x[3:], h[3:]) + np.cross(x[:3], h[:3])])

    def _build_tables(self) -> None:
        """Everything but the rotor lag and the pose is one matrix product of a feature row per
        blimp: [nu, nu nu^T, |u| nu, |nu| nu, g_body, trim g_body, rotor state] (64 values) times
        W (64 x 6) times M^-1, where W holds drag, the Kirchhoff terms, fins, gravity moment,
        trim force and the rotor matrix (what keeps numpy fast on a handful of blimps)."""
        p = self.params
        w = np.zeros((64, 6))
        w[0:6] = -np.diag(self.d_lin)
        for i in range(6):
            for j in range(6):
                w[6 + 6 * i + j] = -self._gyro_bilinear(np.eye(6)[i], np.eye(6)[j])
        xf, kf = p.fin_x_m, p.fin_k_n_s2_m2
        fin = np.zeros((6, 6))          # rows: nu component, columns: generalised force
        fin[1, 1], fin[5, 1] = -kf, -kf * xf               # side force -k|u|(v + r xf)
        fin[2, 2], fin[4, 2] = -kf, kf * xf                # lift -k|u|(w - q xf)
        fin[2, 4], fin[4, 4] = kf * xf, -kf * xf * xf      # pitch moment -xf * lift
        fin[1, 5], fin[5, 5] = -kf * xf, -kf * xf * xf     # yaw moment xf * side
        w[42:48] = fin
        w[48:54] = -np.diag(self.d_quad)
        wz = self.m * GRAVITY_M_S2 * self.r_g[2]           # r_g x (m g g_body), r_g = (0,0,z_g)
        w[54 + 1, 3] = -wz
        w[54 + 0, 4] = wz
        w[57:60, 0:3] = np.eye(3)                           # (weight - buoyancy) g_body
        w[60:64] = (self.b_rotor_t.T * self.thrust_max).T   # per unit rotor state
        self._w_force = w
        self._w_accel = w @ self.mass_inv_t
        self._features = np.zeros((self.n, 64))
        f = self._features                     # views that _fill_features writes through
        self._f_outer = f[:, 6:42].reshape(self.n, 6, 6)
        self._f_abs_u, self._f_abs, self._f_trim = f[:, 42:48], f[:, 48:54], f[:, 57:60]
        assert np.shares_memory(self._f_outer, f)
        self._symmetric = bool(np.all(self.reverse == 1.0))

    def _fill_features(self) -> np.ndarray:
        """The feature row of every blimp, written in place (each value one product, as the
        table in _build_tables expects)."""
        f = self._features
        nu = self.nu
        f[:, 0:6] = nu
        np.multiply(nu[:, :, None], nu[:, None, :], out=self._f_outer)
        a = np.abs(nu)
        np.multiply(a[:, 0:1], nu, out=self._f_abs_u)
        np.multiply(a, nu, out=self._f_abs)
        g_body = self.rot[:, 2, :]                           # world down in body axes
        f[:, 54:57] = g_body
        np.multiply(self.trim_n[:, None], g_body, out=self._f_trim)
        s = self.rotor_state
        f[:, 60:64] = s if self._symmetric else np.where(s >= 0.0, s, s * self.reverse)
        return f

    def generalised_force(self) -> np.ndarray:
        """(N, 6) body force and moment about the CB: gravity at the CG and buoyancy at the CB
        (their difference is the trim offset), drag, fins, rotors, minus the Kirchhoff terms."""
        return self._fill_features() @ self._w_force

    def step(self, dt_s: float) -> None:
        """Advance every blimp by dt: rotor lag, Kirchhoff equations
        M d(nu)/dt = -[w x P; w x L + v x P] + [F; M] with [P; L] = M nu, then the pose
        (semi-implicit Euler: new velocities move the pose)."""
        if self._alpha_dt != dt_s:
            self._alpha = 1.0 - np.exp(-dt_s / self.tau_rotor)
            self._alpha_dt = dt_s
        rs = self.rotor_state
        rs += self._alpha * (self.rotor_cmd - rs)
        self.nu_dot = nu_dot = self._fill_features() @ self._w_accel
        nu = self.nu
        nu += nu_dot * dt_s
        rot = self.rot
        self.p += (rot @ nu[:, :3, None])[:, :, 0] * dt_s
        self.q = q = quat_integrate(self.q, nu[:, 3:], dt_s)
        self.rot = quat_to_rotmat(q)

    def sync(self) -> None:
        """Recompute derived state after p/q/nu were set from outside (scenarios, collisions)."""
        self.q = self.q / np.linalg.norm(self.q, axis=1, keepdims=True)
        self.rot = quat_to_rotmat(self.q)

    def velocity_world(self) -> np.ndarray:
        return (self.rot @ self.nu[:, :3, None])[:, :, 0]

    def point_world(self, r_body) -> np.ndarray:
        """(N, 3) world position of a body-fixed point."""
        return self.p + self.rot @ np.asarray(r_body, float)

    def specific_force_at(self, r_body) -> np.ndarray:
        """(N, 3) specific force [m/s^2] body FRD felt at a body-fixed point (what an
        accelerometer there reads): inertial acceleration minus gravity, in body axes."""
        r = np.asarray(r_body, float)
        v, w = self.nu[:, :3], self.nu[:, 3:]
        v_dot, w_dot = self.nu_dot[:, :3], self.nu_dot[:, 3:]
        acc = v_dot + cross(w, v) + cross(w_dot, r) + cross(w, cross(w, r))
        return acc - GRAVITY_M_S2 * self.rot[:, 2, :]
