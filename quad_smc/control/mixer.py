"""Control allocation: thrust and body torques to rotor speeds, with limits.

The allocation matrix maps squared rotor speeds ``u_i = w_i^2`` to
``(T, tau_x, tau_y, tau_z)``. It is built from the vehicle's geometry and the
*controller's own* model coefficients (nominal, or identified per rotor),
never from the plant's truth.

Under saturation roll and pitch torque come first: the collective thrust
(clipped to what the rotors can give) moves by the least that leaves every
rotor room for them, as PX4's mixer does; only a torque wider than the rotors'
whole range is scaled down (roll and pitch together, keeping their direction).
Yaw torque gets what room is left. Speeds are finally clipped to
``[w_min, w_max]``. Thrust first would let a vehicle with little thrust margin
(a climb asking for all of it) tip over at lift-off on its rotors' mismatch.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_sim.config import ConfigError
from quad_sim.vehicle import RotorSet, Vehicle

# Above this the inverse amplifies a wrench's rounding errors past what the rotors can resolve.
MAX_CONDITION = 1e8


def equilibrated_condition(matrix: np.ndarray) -> float:
    """Condition number of ``matrix`` with each row scaled to unit length.

    Scale-free: the rows carry different units (N and N m) and scale with the vehicle (k, k times
    the arm length, alpha), so neither the determinant (which goes with the fourth power of the
    coefficients: 1e-35 for a 30 g vehicle) nor the raw condition number says whether the layout
    is invertible. Scaling the rows removes units and size; what remains is the geometry.
    """
    norms = np.linalg.norm(matrix, axis=1, keepdims=True)
    if not np.all(norms > 0) or not np.all(np.isfinite(matrix)):
        return math.inf
    return float(np.linalg.cond(matrix / norms))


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
    # Roll and pitch before thrust: where a rotor would leave its range, move the collective thrust
    # (each rotor by its share, inverse[:, 0] > 0) by the least that makes room for the torque.
    shift_lo, shift_hi = -np.inf, np.inf
    for j in range(4):
        shift_lo = max(shift_lo, (u_min - base[j] - rp[j]) / inverse[j, 0])
        shift_hi = min(shift_hi, (u_max - base[j] - rp[j]) / inverse[j, 0])
    if shift_lo <= shift_hi:
        shift = min(max(0.0, shift_lo), shift_hi)
    else:                       # the torque alone spans more than the range: centre it, then scale it
        shift = 0.5 * (shift_lo + shift_hi)
    for j in range(4):
        base[j] += shift * inverse[j, 0]
    s_rp = _max_scale(base, rp, u_min, u_max)
    for j in range(4):
        base[j] += s_rp * rp[j]
    s_yaw = _max_scale(base, yaw, u_min, u_max)
    for j in range(4):
        speeds[n, j] = math.sqrt(min(max(base[j] + s_yaw * yaw[j], u_min), u_max))
    return thrust != w[0] or shift != 0.0 or s_rp < 1.0 or s_yaw < 1.0


@njit(cache=True)
def _mix(wrench, inverse, u_min, u_max, thrust_min, thrust_max, speeds, saturated):
    scratch = np.empty((3, 4))
    for n in range(wrench.shape[0]):
        saturated[n] = mix_row(wrench[n], inverse, u_min, u_max, thrust_min, thrust_max, speeds, n, scratch)


class Mixer:
    def __init__(self, vehicle: Vehicle, model: RotorSet | None = None):
        model = model or vehicle.nominal
        self.matrix = allocation_matrix(vehicle.positions, vehicle.spin, model.k, model.alpha)
        cond = equilibrated_condition(self.matrix)
        if not cond < MAX_CONDITION:
            raise ConfigError(f"vehicle '{vehicle.name}': the rotor layout cannot produce every "
                             f"thrust/torque combination (allocation matrix singular: condition number "
                             f"{cond:.3g} with its rows scaled to unit length, limit {MAX_CONDITION:g})")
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
