"""What the controller knows: filtered attitude from the IMU, altitude from sonar.

The controller never sees the plant's state. Attitude and body rates come
from the IMU, optionally low-pass filtered; altitude and climb rate come from
a complementary filter that integrates the accelerometer at the IMU rate and
corrects with the tilt-compensated sonar range when a valid echo arrives.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .filters import LowPass, filter_step

_NO_COEFFS = np.zeros(5)
_NO_STATE = np.zeros((1, 3))
_TAKE_ALL = np.ones(1, dtype=np.bool_)       # sonar_update without a mask (not read)


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _imu_update(q, w, f, filtered, prime, c, az1, az2, rz1, rz2, yaw_raw, yaw_unwrapped, gravity, dt,
                euler, rates, euler_rate, cos_tilt, altitude, climb_rate, raw):
    """The IMU step of every vehicle in one pass: attitude, filter, Euler rates, vertical kinematics.

    The filter (coefficients ``c`` = b0, b1, b2, a1, a2) runs on roll, pitch and a continuous
    (unwrapped) yaw, so the jump at +-pi does not ring.
    """
    b0, b1, b2, a1, a2 = c[0], c[1], c[2], c[3], c[4]
    # raw (3,): work space for roll, pitch, (unwrapped) yaw of one vehicle
    for n in range(q.shape[0]):
        qw, qx, qy, qz = q[n, 0], q[n, 1], q[n, 2], q[n, 3]
        raw[0] = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        raw[1] = math.asin(min(1.0, max(-1.0, 2.0 * (qw * qy - qz * qx))))
        raw[2] = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        if filtered:
            yaw_unwrapped[n] = yaw_unwrapped[n] + _wrap(raw[2] - yaw_raw[n])
            yaw_raw[n] = raw[2]
            raw[2] = yaw_unwrapped[n]
            for j in range(3):
                euler[n, j] = filter_step(raw[j], az1[n], az2[n], j, b0, b1, b2, a1, a2, prime)
                rates[n, j] = filter_step(w[n, j], rz1[n], rz2[n], j, b0, b1, b2, a1, a2, prime)
            euler[n, 2] = _wrap(euler[n, 2])
        else:
            for j in range(3):
                euler[n, j] = raw[j]
                rates[n, j] = w[n, j]
        # Body rates -> ZYX Euler rates.
        phi, theta = euler[n, 0], euler[n, 1]
        p, r_q, r = rates[n, 0], rates[n, 1], rates[n, 2]
        sphi, cphi = math.sin(phi), math.cos(phi)
        ctheta = max(math.cos(theta), 1e-6)
        ttheta = math.sin(theta) / ctheta
        euler_rate[n, 0] = p + (r_q * sphi + r * cphi) * ttheta
        euler_rate[n, 1] = r_q * cphi - r * sphi
        euler_rate[n, 2] = (r_q * sphi + r * cphi) / ctheta
        # Vertical kinematics from the accelerometer (third row of the body-to-world matrix).
        m20 = 2.0 * (qx * qz - qw * qy)
        m21 = 2.0 * (qy * qz + qw * qx)
        m22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        cos_tilt[n] = m22
        a_up = m20 * f[n, 0] + m21 * f[n, 1] + m22 * f[n, 2] - gravity
        altitude[n] = altitude[n] + climb_rate[n] * dt + 0.5 * a_up * dt * dt
        climb_rate[n] = climb_rate[n] + a_up * dt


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
        self._raw = np.zeros(3)
        af = self.angle_filter
        self._coeffs = _NO_COEFFS if af is None else np.array(af.b + af.a)

    def row_state(self) -> list[np.ndarray]:
        """Every array with a row per vehicle that the next sample reads or writes: what a rejected sample of
        one vehicle must leave as it was (the controller runtime restores these rows)."""
        filters = [a for f in (self.angle_filter, self.rate_filter) if f is not None for a in f.row_state()]
        return [self.altitude, self.climb_rate, self.euler, self.euler_rate, self.rates, self._cos_tilt,
                self._last_sonar_t, self._yaw_raw, self._yaw_unwrapped, *filters]

    # The outputs (euler, rates, euler_rate, altitude, climb_rate) are written in place, one sample after
    # the other: no allocation per sample. Keep a copy of what you want to keep.

    def imu_update(self, orientation: np.ndarray, rates: np.ndarray, specific_force: np.ndarray) -> None:
        q = np.ascontiguousarray(orientation, dtype=float)
        w = np.ascontiguousarray(rates, dtype=float)
        f = np.ascontiguousarray(specific_force, dtype=float)
        af, rf = self.angle_filter, self.rate_filter
        if af is None:
            _imu_update(q, w, f, False, False, _NO_COEFFS, _NO_STATE, _NO_STATE, _NO_STATE, _NO_STATE,
                        self._yaw_raw, self._yaw_unwrapped, self.gravity, self.dt, self.euler, self.rates,
                        self.euler_rate, self._cos_tilt, self.altitude, self.climb_rate, self._raw)
            return
        _imu_update(q, w, f, True, not af.primed, self._coeffs, af.z1, af.z2, rf.z1, rf.z2,
                    self._yaw_raw, self._yaw_unwrapped, self.gravity, self.dt, self.euler, self.rates,
                    self.euler_rate, self._cos_tilt, self.altitude, self.climb_rate, self._raw)
        af.primed = rf.primed = True

    def sonar_update(self, t: float, distance: np.ndarray, period: float, taken: np.ndarray | None = None) -> None:
        """Correct the altitude with a sonar range (REP-117: -inf too close, +inf no echo); ``taken`` (N,), when
        given: the vehicles whose range the runtime took (the others' correct nothing)."""
        _sonar_correct(np.ascontiguousarray(distance, dtype=float), _TAKE_ALL if taken is None else taken,
                       taken is not None, self._cos_tilt, t, self.l1 * period, self.l2 * period, self.altitude,
                       self.climb_rate, self._last_sonar_t)

    def altitude_update(self, t: float, z: np.ndarray, period: float) -> None:
        """Correct the altitude with a measured height above the take-off point (odometry's z) [m]."""
        _height_correct(np.ascontiguousarray(z, dtype=float), t, self.l1 * period, self.l2 * period, self.altitude,
                        self.climb_rate, self._last_sonar_t)


# The observer's correction, per vehicle: an invalid measurement leaves the estimate where it is.

@njit(cache=True)
def _observe(n, z, valid, t, gain1, gain2, altitude, climb_rate, last_t):
    innovation = z - altitude[n] if valid else 0.0
    altitude[n] += gain1 * innovation
    climb_rate[n] += gain2 * innovation
    if valid:
        last_t[n] = t


@njit(cache=True)
def _sonar_correct(distance, taken, masked, cos_tilt, t, gain1, gain2, altitude, climb_rate, last_t):
    """A range (tilt-compensated; closer than the minimum: on the ground) corrects the altitude; ``masked``:
    only where ``taken``."""
    for n in range(distance.shape[0]):
        d = distance[n] if not masked or taken[n] else np.nan
        too_close = d == -np.inf
        valid = math.isfinite(d) or too_close
        z = 0.0 if too_close else (d if valid else 0.0) * cos_tilt[n]
        _observe(n, z, valid, t, gain1, gain2, altitude, climb_rate, last_t)


@njit(cache=True)
def _height_correct(z, t, gain1, gain2, altitude, climb_rate, last_t):
    for n in range(z.shape[0]):
        valid = math.isfinite(z[n])
        _observe(n, z[n] if valid else 0.0, valid, t, gain1, gain2, altitude, climb_rate, last_t)
