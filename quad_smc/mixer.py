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

import numpy as np

from quad_sim.vehicle import RotorSet, Vehicle


def allocation_matrix(positions: np.ndarray, spin: np.ndarray, k: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """4x4 matrix A with (T, tau_x, tau_y, tau_z) = A @ w^2."""
    k, alpha = np.asarray(k, float), np.asarray(alpha, float)
    return np.stack([k, positions[:, 1] * k, -positions[:, 0] * k, -spin * alpha])


def _max_scale(base: np.ndarray, step: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Largest s in [0, 1] with lo <= base + s * step <= hi on every rotor, (N,)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(step > 0, (hi - base) / step, np.where(step < 0, (lo - base) / step, np.inf))
    return np.clip(room.min(axis=1), 0.0, 1.0)


class Mixer:
    def __init__(self, vehicle: Vehicle, model: RotorSet | None = None):
        model = model or vehicle.nominal
        self.matrix = allocation_matrix(vehicle.positions, vehicle.spin, model.k, model.alpha)
        if abs(np.linalg.det(self.matrix)) < 1e-30 or np.linalg.cond(self.matrix) > 1e12:
            raise ValueError(f"vehicle '{vehicle.name}': the rotor layout cannot produce every "
                             "thrust/torque combination (allocation matrix is singular)")
        self.inverse = np.linalg.inv(self.matrix)
        self.spin = vehicle.spin
        self.u_min = vehicle.rotor_speed_min ** 2
        self.u_max = vehicle.rotor_speed_max ** 2
        self._thrust_col = self.inverse[:, 0]
        # Thrust range for which every rotor stays within its limits.
        self.thrust_min = float(np.max(self.u_min / self._thrust_col))
        self.thrust_max = float(np.min(self.u_max / self._thrust_col))

    def mix(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) wrench -> (N, 4) rotor speeds [rad/s] and (N,) saturated flags."""
        thrust = np.clip(wrench[:, 0], self.thrust_min, self.thrust_max)
        u_thrust = thrust[:, None] * self._thrust_col
        u_rp = wrench[:, 1:3] @ self.inverse[:, 1:3].T
        u_yaw = wrench[:, 3:4] * self.inverse[:, 3]
        s_rp = _max_scale(u_thrust, u_rp, self.u_min, self.u_max)
        base = u_thrust + s_rp[:, None] * u_rp
        s_yaw = _max_scale(base, u_yaw, self.u_min, self.u_max)
        u = np.clip(base + s_yaw[:, None] * u_yaw, self.u_min, self.u_max)
        saturated = (thrust != wrench[:, 0]) | (s_rp < 1.0) | (s_yaw < 1.0)
        return np.sqrt(u), saturated

    def wrench(self, speeds: np.ndarray) -> np.ndarray:
        """What the model expects the rotors at ``speeds`` (N, 4) to produce, (N, 4)."""
        return (speeds ** 2) @ self.matrix.T
