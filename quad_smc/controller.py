"""Attitude and altitude controller: law, model inversion and mixer.

``FlightController.update(t, estimate, reference)`` takes what the estimator
knows and the setpoint ``(N, 4)`` = (roll, pitch, yaw [rad], altitude [m]) and
returns rotor-speed commands ``(N, 4)`` [rad/s]. The model it inverts is the
controller's own (vehicle geometry and inertias, nominal or identified rotor
coefficients): the plant's truth never enters here.
"""
from __future__ import annotations

import numpy as np

from quad_sim.rotation import wrap_angle
from quad_sim.vehicle import RotorSet, Vehicle

from .estimator import Estimator
from .laws import LAWS
from .mixer import Mixer


class FlightController:
    def __init__(self, vehicle: Vehicle, gains: dict, law: str | None = None, batch: int = 1,
                 rate: float = 500.0, model: RotorSet | None = None):
        law = law or gains["controller"]
        if law not in LAWS:
            raise ValueError(f"unknown controller '{law}' (expected one of {', '.join(LAWS)})")
        self.vehicle, self.batch, self.dt = vehicle, batch, 1.0 / rate
        self.law = LAWS[law](gains, batch, self.dt)
        self.mixer = Mixer(vehicle, model)
        self.speeds = np.zeros((batch, 4))
        self.saturated = np.zeros(batch, dtype=bool)
        self.wrench = np.zeros((batch, 4))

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

    def update(self, t: float, est: Estimator, reference: np.ndarray) -> np.ndarray:
        v = self.vehicle
        euler, rate = est.euler, est.euler_rate
        measured = np.column_stack([euler, est.altitude])
        e = reference - measured
        e[:, 2] = wrap_angle(e[:, 2])
        de = -np.column_stack([rate, est.climb_rate])
        a = self.law.update(e, de, self.saturated)

        ix, iy, iz = v.inertia
        dphi, dtheta, dpsi = rate[:, 0], rate[:, 1], rate[:, 2]
        omega_r = self.speeds @ v.spin
        w = self.wrench
        tilt = np.maximum(np.cos(euler[:, 0]) * np.cos(euler[:, 1]), 0.5)
        w[:, 0] = v.mass * (v.gravity + a[:, 3]) / tilt
        w[:, 1] = ix * a[:, 0] - dtheta * dpsi * (iy - iz) + v.rotor_inertia * dtheta * omega_r
        w[:, 2] = iy * a[:, 1] - dphi * dpsi * (iz - ix) - v.rotor_inertia * dphi * omega_r
        w[:, 3] = iz * a[:, 2] - dphi * dtheta * (ix - iy)
        self.speeds, self.saturated = self.mixer.mix(w)
        return self.speeds
