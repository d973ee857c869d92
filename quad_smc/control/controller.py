"""Attitude and altitude controller: law, model inversion and mixer.

``FlightController.update(t, estimate, reference)`` takes what the estimator
knows and the setpoint ``(N, 4)`` = (roll, pitch, yaw [rad], altitude [m]) and
returns rotor-speed commands ``(N, 4)`` [rad/s]. The model it inverts is the
controller's own (vehicle geometry and inertias, nominal or identified rotor
coefficients): the plant's truth never enters here.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_sim.vehicle import RotorSet, Vehicle

from .estimator import Estimator
from .laws import LAWS
from .mixer import Mixer, mix_row


class FlightController:
    def __init__(self, vehicle: Vehicle, gains: dict, law: str | None = None, batch: int = 1,
                 rate: float = 500.0, model: RotorSet | None = None):
        law = law or gains["controller"]
        if law not in LAWS:
            raise ValueError(f"unknown controller '{law}' (expected one of {', '.join(LAWS)})")
        self.vehicle, self.batch, self.dt = vehicle, batch, 1.0 / rate
        self.law = LAWS[law](gains, batch, self.dt)
        self.mixer = Mixer(vehicle, model)
        # Written in place on every update (no allocation per sample): ``update`` returns ``speeds`` itself.
        self.speeds = np.zeros((batch, 4))
        self.saturated = np.zeros(batch, dtype=bool)
        self.wrench = np.zeros((batch, 4))
        self._e, self._de = np.zeros((batch, 4)), np.zeros((batch, 4))
        self._scratch = np.zeros((3, 4))
        self._body = np.array([vehicle.mass, vehicle.gravity, *vehicle.inertia, vehicle.rotor_inertia], float)

    def new_estimator(self, gains: dict, imu_rate: float, sonar_min_range: float = 0.02) -> Estimator:
        cutoff = gains["filter.cutoff_ratio"] * imu_rate if gains["filter.enabled"] else None
        return Estimator(self.batch, imu_rate, self.vehicle.gravity, cutoff, gains["filter.order"],
                         gains["altitude_observer_bandwidth"], sonar_min_range)

    def retune(self, gains: dict, law: str | None = None) -> None:
        """New gains (or law) in flight: integral and adapted gain carry over where both laws have them."""
        old = self.law
        self.law = LAWS[law or gains["controller"]](gains, self.batch, self.dt)
        if old.integrator is not None and self.law.integrator is not None:
            self.law.integrator.value = np.clip(old.integrator.value, -self.law.integrator.limit,
                                                self.law.integrator.limit)
        if hasattr(old, "M") and hasattr(self.law, "M_min"):
            self.law.M = np.clip(old.M, self.law.M_min, self.law.M_max)

    @property
    def integral(self) -> np.ndarray | None:
        """The integral terms' output (N, 4) [rad/s^2 | m/s^2], or None for laws without one."""
        integ = self.law.integrator
        return None if integ is None else integ.gain * integ.value

    def row_state(self) -> list[np.ndarray]:
        """Every array with a row per vehicle that an update changes: the law's, the last speeds the allocation
        starts from, and the outputs."""
        return [self.speeds, self.saturated, self.wrench, self._e, self._de, *self.law.row_state()]

    def update(self, t: float, est: Estimator, reference: np.ndarray) -> np.ndarray:
        """Rotor speeds (N, 4) for the estimate and the setpoint: ``self.speeds``, overwritten by the next call."""
        e, de = self._e, self._de
        _errors(est.euler, est.euler_rate, est.altitude, est.climb_rate,
                np.ascontiguousarray(reference, dtype=float), e, de)
        a = self.law.update(e, de, self.saturated)      # the law reads the last step's saturation
        m = self.mixer
        # In place: each vehicle's row of the last command is read (the rotors' net spin) before it is written.
        _allocate(a, est.euler, est.euler_rate, self.speeds, self._body, self.vehicle.spin, m.inverse, m.u_min,
                  m.u_max, m.thrust_min, m.thrust_max, self.wrench, self.speeds, self.saturated, self._scratch)
        return self.speeds


@njit(cache=True)
def _errors(euler, euler_rate, altitude, climb_rate, reference, e, de):
    """e = reference - (roll, pitch, yaw, altitude), yaw wrapped; de = -(their rates)."""
    for n in range(e.shape[0]):
        for j in range(3):
            e[n, j] = reference[n, j] - euler[n, j]
            de[n, j] = -euler_rate[n, j]
        e[n, 2] = (e[n, 2] + math.pi) % (2.0 * math.pi) - math.pi
        e[n, 3] = reference[n, 3] - altitude[n]
        de[n, 3] = -climb_rate[n]


@njit(cache=True)
def _allocate(a, euler, rate, last_speeds, body, spin, inverse, u_min, u_max, thrust_min, thrust_max,
              wrench, speeds, saturated, scratch):
    """Axis accelerations -> thrust and torques (model inversion with gyroscopic terms) -> rotor speeds.

    ``body`` = (mass, gravity, Ix, Iy, Iz, rotor inertia); the rotors' net spin uses the last command;
    ``scratch`` (3, 4) is the mixer's work space.
    """
    mass, gravity, ix, iy, iz, jr = body[0], body[1], body[2], body[3], body[4], body[5]
    for n in range(a.shape[0]):
        dphi, dtheta, dpsi = rate[n, 0], rate[n, 1], rate[n, 2]
        omega_r = 0.0
        for j in range(4):
            omega_r += last_speeds[n, j] * spin[j]
        tilt = max(math.cos(euler[n, 0]) * math.cos(euler[n, 1]), 0.5)
        w = wrench[n]
        w[0] = mass * (gravity + a[n, 3]) / tilt
        w[1] = ix * a[n, 0] - dtheta * dpsi * (iy - iz) + jr * dtheta * omega_r
        w[2] = iy * a[n, 1] - dphi * dpsi * (iz - ix) - jr * dphi * omega_r
        w[3] = iz * a[n, 2] - dphi * dtheta * (ix - iy)
        saturated[n] = mix_row(w, inverse, u_min, u_max, thrust_min, thrust_max, speeds, n, scratch)
