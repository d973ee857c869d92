"""Batch rotation helpers. Quaternions are (w, x, y, z), body to world (FLU to ENU).

Euler angles are roll, pitch, yaw in the ZYX convention (REP-103).
"""
from __future__ import annotations

import numpy as np


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3) roll, pitch, yaw [rad]."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw [rad] -> (..., 4) quaternions."""
    e = np.asarray(euler, dtype=float)
    cr, sr = np.cos(e[..., 0] / 2), np.sin(e[..., 0] / 2)
    cp, sp = np.cos(e[..., 1] / 2), np.sin(e[..., 1] / 2)
    cy, sy = np.cos(e[..., 2] / 2), np.sin(e[..., 2] / 2)
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3, 3) rotation matrices (body to world)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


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
