"""Batch rotation helpers. Quaternions are (w, x, y, z), body to world (FLU to ENU).

Euler angles are roll, pitch, yaw in the ZYX convention (REP-103). The
kernels loop over the batch in numba: these helpers run several times per
control step, and for one vehicle numpy's per-call overhead would dominate.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def quat_to_euler_into(q, out):
    """Quaternions ``q`` (N, 4) [w, x, y, z] as roll, pitch, yaw (N, 3) [rad] into ``out``: no allocation."""
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i, 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        out[i, 1] = np.arcsin(min(1.0, max(-1.0, 2.0 * (w * y - z * x))))
        out[i, 2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def euler_to_quat_into(e, out):
    """Roll, pitch, yaw ``e`` (N, 3) [rad] as quaternions (N, 4) [w, x, y, z] into ``out``: no allocation."""
    for i in range(e.shape[0]):
        cr, sr = np.cos(e[i, 0] / 2), np.sin(e[i, 0] / 2)
        cp, sp = np.cos(e[i, 1] / 2), np.sin(e[i, 1] / 2)
        cy, sy = np.cos(e[i, 2] / 2), np.sin(e[i, 2] / 2)
        out[i, 0] = cr * cp * cy + sr * sp * sy
        out[i, 1] = sr * cp * cy - cr * sp * sy
        out[i, 2] = cr * sp * cy + sr * cp * sy
        out[i, 3] = cr * cp * sy - sr * sp * cy


@njit(cache=True)
def quat_to_matrix_into(q, out):
    """Quaternions ``q`` (N, 4) as rotation matrices body to world (N, 3, 3) into ``out``: no allocation."""
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i, 0, 0] = 1 - 2 * (y * y + z * z); out[i, 0, 1] = 2 * (x * y - w * z); out[i, 0, 2] = 2 * (x * z + w * y)
        out[i, 1, 0] = 2 * (x * y + w * z); out[i, 1, 1] = 1 - 2 * (x * x + z * z); out[i, 1, 2] = 2 * (y * z - w * x)
        out[i, 2, 0] = 2 * (x * z - w * y); out[i, 2, 1] = 2 * (y * z + w * x); out[i, 2, 2] = 1 - 2 * (x * x + y * y)


def _batch(fn, a, width_in, out_shape):
    a = np.asarray(a, dtype=float)
    flat = np.ascontiguousarray(a.reshape(-1, width_in))
    out = np.empty((flat.shape[0],) + out_shape)
    fn(flat, out)
    return out.reshape(a.shape[:-1] + out_shape)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3) roll, pitch, yaw [rad]."""
    return _batch(quat_to_euler_into, q, 4, (3,))


#: ``quat_to_euler_into(q, out)``: (N, 4) quaternions -> roll, pitch, yaw into ``out`` (N, 3), both C-contiguous
#: float arrays: the kernel itself, for a caller that keeps its arrays (no allocation, no reshaping).
quat_to_euler_into = quat_to_euler_into


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw [rad] -> (..., 4) quaternions."""
    return _batch(euler_to_quat_into, euler, 3, (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3, 3) rotation matrices (body to world)."""
    return _batch(quat_to_matrix_into, q, 4, (3, 3))


def euler_rates(euler: np.ndarray, body_rates: np.ndarray) -> np.ndarray:
    """Body rates p, q, r -> Euler angle rates (roll', pitch', yaw') for ZYX angles."""
    phi, theta = euler[..., 0], euler[..., 1]
    p, q, r = body_rates[..., 0], body_rates[..., 1], body_rates[..., 2]
    sphi, cphi = np.sin(phi), np.cos(phi)
    ctheta = np.maximum(np.cos(theta), 1e-6)
    ttheta = np.sin(theta) / ctheta
    return np.stack([p + (q * sphi + r * cphi) * ttheta,
                     q * cphi - r * sphi,
                     (q * sphi + r * cphi) / ctheta], axis=-1)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
