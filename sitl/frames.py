"""Frame conventions of the simulator (DESIGN.md contract 7): world NED with its origin at a floor
corner of the room (so height above the floor is -z), body FRD, quaternions [w, x, y, z] rotating
body vectors into the world, camera frame x right / y down / z forward (= body y, z, x).
All functions take stacked arrays (..., 4) or (..., 3) so that every blimp is handled at once.
"""

from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.80665


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions [w, x, y, z] -> (..., 3, 3) body-to-world rotation matrices."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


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
    """Advance quaternions by a constant body rate over dt (exact exponential map), renormalised."""
    angle = np.linalg.norm(omega_body_rad_s, axis=-1, keepdims=True) * dt_s
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle > 1e-12, omega_body_rad_s * dt_s / np.maximum(angle, 1e-300), 0.0)
    dq = np.concatenate([np.cos(half), axis * np.sin(half)], axis=-1)
    w1, x1, y1, z1 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    w2, x2, y2, z2 = dq[..., 0], dq[..., 1], dq[..., 2], dq[..., 3]
    out = np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                    w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                    w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                    w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def body_to_camera(v_body: np.ndarray) -> np.ndarray:
    """Body FRD -> camera (x right, y down, z forward): a permutation, no sign change."""
    return v_body[..., [1, 2, 0]]
