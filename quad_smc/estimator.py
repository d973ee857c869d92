"""What the controller knows: filtered attitude from the IMU, altitude from sonar.

The controller never sees the plant's state. Attitude and body rates come
from the IMU, optionally low-pass filtered; altitude and climb rate come from
a complementary filter that integrates the accelerometer at the IMU rate and
corrects with the tilt-compensated sonar range when a valid echo arrives.
"""
from __future__ import annotations

import numpy as np

from quad_sim.rotation import euler_rates, quat_to_euler, quat_to_matrix, wrap_angle

from .filters import LowPass


class Estimator:
    def __init__(self, batch: int, imu_rate: float, gravity: float, filter_cutoff_hz: float | None = None,
                 filter_order: int = 2, altitude_bandwidth: float = 6.0, sonar_min_range: float = 0.02):
        self.batch, self.dt, self.gravity = batch, 1.0 / imu_rate, gravity
        self.angle_filter = self.rate_filter = None
        if filter_cutoff_hz:
            self.angle_filter = LowPass(filter_cutoff_hz, imu_rate, filter_order, (batch, 3))
            self.rate_filter = LowPass(filter_cutoff_hz, imu_rate, filter_order, (batch, 3))
        # Observer gains (continuous form): poles of s^2 + l1 s + l2 at -bandwidth (critically damped).
        self.l1, self.l2 = 2.0 * altitude_bandwidth, altitude_bandwidth ** 2
        self.sonar_min_range = sonar_min_range
        self.altitude = np.zeros(batch)
        self.climb_rate = np.zeros(batch)
        self.euler = np.zeros((batch, 3))
        self.euler_rate = np.zeros((batch, 3))
        self.rates = np.zeros((batch, 3))
        self._cos_tilt = np.ones(batch)
        self._last_sonar_t = np.full(batch, -np.inf)
        self._yaw_raw = np.zeros(batch)
        self._yaw_unwrapped = np.zeros(batch)

    def imu_update(self, orientation: np.ndarray, rates: np.ndarray, specific_force: np.ndarray) -> None:
        euler = quat_to_euler(orientation)
        if self.angle_filter is not None:
            # Filter a continuous (unwrapped) yaw so the jump at +-pi does not ring.
            self._yaw_unwrapped = self._yaw_unwrapped + wrap_angle(euler[:, 2] - self._yaw_raw)
            self._yaw_raw = euler[:, 2]
            euler = self.angle_filter(np.stack([euler[:, 0], euler[:, 1], self._yaw_unwrapped], axis=1))
            euler[:, 2] = wrap_angle(euler[:, 2])
            rates = self.rate_filter(rates)
        self.euler, self.rates = euler, rates
        self.euler_rate = euler_rates(euler, rates)
        rot = quat_to_matrix(orientation)
        self._cos_tilt = rot[:, 2, 2]
        a_up = np.einsum("nj,nj->n", rot[:, 2, :], specific_force) - self.gravity
        self.altitude = self.altitude + self.climb_rate * self.dt + 0.5 * a_up * self.dt ** 2
        self.climb_rate = self.climb_rate + a_up * self.dt

    def sonar_update(self, t: float, distance: np.ndarray, period: float) -> None:
        """Correct the altitude with a sonar range (REP-117: -inf too close, +inf no echo)."""
        too_close = np.isneginf(distance)
        valid = np.isfinite(distance) | too_close
        z = np.where(too_close, 0.0, np.where(valid, distance, 0.0) * self._cos_tilt)
        innovation = np.where(valid, z - self.altitude, 0.0)
        self.altitude = self.altitude + self.l1 * period * innovation
        self.climb_rate = self.climb_rate + self.l2 * period * innovation
        self._last_sonar_t = np.where(valid, t, self._last_sonar_t)
