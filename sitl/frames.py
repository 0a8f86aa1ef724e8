"""Frame conventions of the simulator (DESIGN.md contract 7): world NED with its origin at a floor
corner of the room (so height above the floor is -z), body FRD, quaternions [w, x, y, z] rotating
body vectors into the world, camera frame x right / y down / z forward (= body y, z, x).
All functions take stacked arrays (..., 4) or (..., 3) so that every blimp is handled at once.
"""

from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.80665


def _bilinear_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant tables that turn the bilinear maps below into one outer product and one matrix
    product, which is what keeps small stacked arrays fast in numpy."""
    rot = np.zeros((4, 4, 9))          # R[i, j] = sum_ab q_a q_b rot[a, b, 3 i + j]
    w, x, y, z = range(4)

    def put(i, j, terms):
        for sign, a, b in terms:
            rot[a, b, 3 * i + j] += sign

    put(0, 0, [(1, w, w), (1, x, x), (-1, y, y), (-1, z, z)])
    put(0, 1, [(2, x, y), (-2, w, z)])
    put(0, 2, [(2, x, z), (2, w, y)])
    put(1, 0, [(2, x, y), (2, w, z)])
    put(1, 1, [(1, w, w), (-1, x, x), (1, y, y), (-1, z, z)])
    put(1, 2, [(2, y, z), (-2, w, x)])
    put(2, 0, [(2, x, z), (-2, w, y)])
    put(2, 1, [(2, y, z), (2, w, x)])
    put(2, 2, [(1, w, w), (-1, x, x), (-1, y, y), (1, z, z)])
    qmul = np.zeros((4, 4, 4))         # (p (x) r)_i = sum_ab p_a r_b qmul[a, b, i]
    for sign, a, b, i in [(1, w, w, 0), (-1, x, x, 0), (-1, y, y, 0), (-1, z, z, 0),
                          (1, w, x, 1), (1, x, w, 1), (1, y, z, 1), (-1, z, y, 1),
                          (1, w, y, 2), (-1, x, z, 2), (1, y, w, 2), (1, z, x, 2),
                          (1, w, z, 3), (1, x, y, 3), (-1, y, x, 3), (1, z, w, 3)]:
        qmul[a, b, i] += sign
    crs = np.zeros((3, 3, 3))          # (a x b)_i = sum_jk a_j b_k crs[j, k, i]
    for i, j, k in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]:
        crs[j, k, i] = 1.0
        crs[k, j, i] = -1.0
    return rot.reshape(16, 9), qmul.reshape(16, 4), crs.reshape(9, 3)


_ROT, _QMUL, _CROSS = _bilinear_tables()
# q (x) (0, h) for a pure-vector h: the rows of _QMUL with b in 1..3.
_QMUL_VEC = _QMUL.reshape(4, 4, 4)[:, 1:, :].reshape(12, 4).copy()
_ONES4 = np.ones(4)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis of stacked 3-vectors (broadcasts like numpy)."""
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (9,)) @ _CROSS


def quat_mul(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product p (x) r of stacked quaternions [w, x, y, z]."""
    outer = p[..., :, None] * r[..., None, :]
    return outer.reshape(outer.shape[:-2] + (16,)) @ _QMUL


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions [w, x, y, z] -> (..., 3, 3) body-to-world rotation matrices."""
    outer = q[..., :, None] * q[..., None, :]
    return (outer.reshape(q.shape[:-1] + (16,)) @ _ROT).reshape(q.shape[:-1] + (3, 3))


def euler_to_quat(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """ZYX (yaw, pitch, roll) Euler angles -> quaternion [w, x, y, z] (MAVLink convention)."""
    cr, sr = np.cos(np.asarray(roll_rad) / 2), np.sin(np.asarray(roll_rad) / 2)
    cp, sp = np.cos(np.asarray(pitch_rad) / 2), np.sin(np.asarray(pitch_rad) / 2)
    cy, sy = np.cos(np.asarray(yaw_rad) / 2), np.sin(np.asarray(yaw_rad) / 2)
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3) [roll, pitch, yaw] in radians (ZYX)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_integrate(q: np.ndarray, omega_body_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Advance quaternions by a constant body rate over dt: q <- q (x) (1, w dt / 2), then
    renormalised (a rotation by 2 atan(|w| dt / 2): exact to third order in the step angle)."""
    h = (0.5 * dt_s) * omega_body_rad_s
    outer = q[..., :, None] * h[..., None, :]
    out = q + outer.reshape(q.shape[:-1] + (12,)) @ _QMUL_VEC
    out /= np.sqrt((out * out) @ _ONES4)[..., None]
    return out


def body_to_camera(v_body: np.ndarray) -> np.ndarray:
    """Body FRD -> camera (x right, y down, z forward): a permutation, no sign change."""
    return v_body[..., [1, 2, 0]]
