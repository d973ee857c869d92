"""Control allocation: thrust and body torques to rotor speeds, with limits.

The allocation matrix maps squared rotor speeds ``u_i = w_i^2`` to
``(T, tau_x, tau_y, tau_z)``. It is built from the vehicle's geometry and the
*controller's own* model coefficients (nominal, or identified per rotor),
never from the plant's truth.

Under saturation thrust is kept first (clipped to what the rotors can give),
then roll and pitch torque are scaled down together (keeping their direction),
and yaw torque last. Speeds are finally clipped to ``[w_min, w_max]``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_sim.vehicle import RotorSet, Vehicle


def allocation_matrix(positions: np.ndarray, spin: np.ndarray, k: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """4x4 matrix A with (T, tau_x, tau_y, tau_z) = A @ w^2."""
    k, alpha = np.asarray(k, float), np.asarray(alpha, float)
    return np.stack([k, positions[:, 1] * k, -positions[:, 0] * k, -spin * alpha])


@njit(cache=True)
def _max_scale(base, step, lo, hi):
    """Largest s in [0, 1] with lo <= base + s * step <= hi on every rotor."""
    room = np.inf
    for j in range(4):
        if step[j] > 0:
            r = (hi - base[j]) / step[j]
        elif step[j] < 0:
            r = (lo - base[j]) / step[j]
        else:
            continue
        room = min(room, r)
    return min(max(room, 0.0), 1.0)


@njit(cache=True)
def mix_row(w, inverse, u_min, u_max, thrust_min, thrust_max, speeds, n, scratch):
    """Mix one wrench ``w`` (T, tau_x, tau_y, tau_z) into ``speeds[n]``; True when saturated.

    ``scratch`` is a (3, 4) work array (allocated once per batch, not per vehicle).
    """
    thrust = min(max(w[0], thrust_min), thrust_max)
    base, rp, yaw = scratch[0], scratch[1], scratch[2]
    for j in range(4):
        base[j] = thrust * inverse[j, 0]
        rp[j] = w[1] * inverse[j, 1] + w[2] * inverse[j, 2]
        yaw[j] = w[3] * inverse[j, 3]
    s_rp = _max_scale(base, rp, u_min, u_max)
    for j in range(4):
        base[j] += s_rp * rp[j]
    s_yaw = _max_scale(base, yaw, u_min, u_max)
    for j in range(4):
        speeds[n, j] = math.sqrt(min(max(base[j] + s_yaw * yaw[j], u_min), u_max))
    return thrust != w[0] or s_rp < 1.0 or s_yaw < 1.0


@njit(cache=True)
def _mix(wrench, inverse, u_min, u_max, thrust_min, thrust_max, speeds, saturated):
    scratch = np.empty((3, 4))
    for n in range(wrench.shape[0]):
        saturated[n] = mix_row(wrench[n], inverse, u_min, u_max, thrust_min, thrust_max, speeds, n, scratch)


class Mixer:
    def __init__(self, vehicle: Vehicle, model: RotorSet | None = None):
        model = model or vehicle.nominal
        self.matrix = allocation_matrix(vehicle.positions, vehicle.spin, model.k, model.alpha)
        if abs(np.linalg.det(self.matrix)) < 1e-30 or np.linalg.cond(self.matrix) > 1e12:
            raise ValueError(f"vehicle '{vehicle.name}': the rotor layout cannot produce every "
                             "thrust/torque combination (allocation matrix is singular)")
        self.inverse = np.linalg.inv(self.matrix)
        self.spin = vehicle.spin
        self.u_min = float(vehicle.rotor_speed_min ** 2)
        self.u_max = float(vehicle.rotor_speed_max ** 2)
        self._thrust_col = self.inverse[:, 0]
        # Thrust range for which every rotor stays within its limits.
        self.thrust_min = float(np.max(self.u_min / self._thrust_col))
        self.thrust_max = float(np.min(self.u_max / self._thrust_col))

    def mix(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) wrench -> (N, 4) rotor speeds [rad/s] and (N,) saturated flags."""
        wrench = np.ascontiguousarray(wrench, dtype=float)
        speeds, saturated = np.empty((wrench.shape[0], 4)), np.empty(wrench.shape[0], dtype=np.bool_)
        _mix(wrench, self.inverse, self.u_min, self.u_max, self.thrust_min, self.thrust_max, speeds, saturated)
        return speeds, saturated

    def wrench(self, speeds: np.ndarray) -> np.ndarray:
        """What the model expects the rotors at ``speeds`` (N, 4) to produce, (N, 4)."""
        return (speeds ** 2) @ self.matrix.T
