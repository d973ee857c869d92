"""The four control laws, each over the axes (roll, pitch, yaw, altitude) at once.

A law turns the tracking error ``e = reference - measurement`` and its rate
into the acceleration each axis should have (rad/s^2, or m/s^2 for altitude);
:mod:`quad_smc.controller` turns that into thrust and torques with the model.
Arrays are ``(N, 4)``: batch first, one column per axis.

* ``smc``: sliding surface ``s = de + lambda e``; ``a = lambda de + M sat(s / Phi)``
  (``Phi = 0`` switches with ``sign``).
* ``smc_oc``: the same plus the offset-cancellation term ``C * int(e) dt``.
* ``adaptive_smc``: the same surface with the switching gain adapted online,
  ``dM/dt = gamma |s|`` outside a dead zone, between ``M`` and ``M_max``.
* ``pid``: ``a = kp e + ki int(e) dt + kd de_f`` with ``de_f`` low-pass filtered.

Every integral has anti-windup: it integrates only while ``|e|`` is inside
``integration_band`` and stops growing while the mixer saturates; its output
is clamped to ``integral_limit``.
"""
from __future__ import annotations

import numpy as np

from .filters import LowPass

AXES = ("roll", "pitch", "yaw", "altitude")


class Integrator:
    """Anti-windup integral of the error, (N, 4)."""

    def __init__(self, batch: int, gain: np.ndarray, output_limit: np.ndarray, band: np.ndarray):
        self.gain = np.asarray(gain, float)
        with np.errstate(divide="ignore"):
            self.limit = np.where(self.gain > 0, np.asarray(output_limit, float) / self.gain, 0.0)
        self.band = np.asarray(band, float)
        self.value = np.zeros((batch, 4))

    def update(self, e: np.ndarray, dt: float, saturated: np.ndarray) -> np.ndarray:
        growing = saturated[:, None] & (e * self.value > 0)
        active = (np.abs(e) < self.band) & ~growing
        self.value = np.clip(np.where(active, self.value + e * dt, self.value), -self.limit, self.limit)
        return self.gain * self.value


class SlidingMode:
    """Conventional SMC (``smc``)."""

    name = "smc"

    def __init__(self, gains: dict, batch: int, dt: float):
        self.lam = np.asarray(gains["gains.smc.lambda"], float)
        self.M = np.broadcast_to(np.asarray(gains["gains.smc.M"], float), (batch, 4)).copy()
        self.phi = np.asarray(gains["gains.smc.boundary_layer"], float)
        self.dt, self.batch = dt, batch
        self.integrator: Integrator | None = None
        self.s = np.zeros((batch, 4))

    def switching(self, s: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.phi > 0, np.clip(s / self.phi, -1.0, 1.0), np.sign(s))

    def update(self, e: np.ndarray, de: np.ndarray, saturated: np.ndarray) -> np.ndarray:
        self.s = de + self.lam * e
        return self.lam * de + self.M * self.switching(self.s)


class SlidingModeOffsetCancellation(SlidingMode):
    """SMC with offset cancellation (``smc_oc``): the paper's proposal."""

    name = "smc_oc"

    def __init__(self, gains: dict, batch: int, dt: float):
        super().__init__(gains, batch, dt)
        self.integrator = Integrator(batch, gains["gains.smc_oc.C"], gains["gains.smc_oc.integral_limit"],
                                     gains["gains.integration_band"])

    def update(self, e, de, saturated):
        return super().update(e, de, saturated) + self.integrator.update(e, self.dt, saturated)


class AdaptiveSlidingMode(SlidingMode):
    """SMC with the switching gain adapted online (``adaptive_smc``)."""

    name = "adaptive_smc"

    def __init__(self, gains: dict, batch: int, dt: float):
        super().__init__(gains, batch, dt)
        self.M_min = self.M.copy()
        self.gamma = np.asarray(gains["gains.adaptive_smc.gamma"], float)
        self.M_max = np.asarray(gains["gains.adaptive_smc.M_max"], float)
        self.dead_zone = np.asarray(gains["gains.adaptive_smc.dead_zone"], float)

    def update(self, e, de, saturated):
        a = super().update(e, de, saturated)
        grow = np.where(np.abs(self.s) > self.dead_zone, self.gamma * np.abs(self.s) * self.dt, 0.0)
        self.M = np.clip(self.M + np.where(saturated[:, None], 0.0, grow), self.M_min, self.M_max)
        return a


class PID:
    """PID per axis with a filtered derivative and an anti-windup integral (``pid``)."""

    name = "pid"

    def __init__(self, gains: dict, batch: int, dt: float):
        self.kp = np.asarray(gains["gains.pid.kp"], float)
        self.kd = np.asarray(gains["gains.pid.kd"], float)
        self.dt = dt
        self.integrator = Integrator(batch, gains["gains.pid.ki"], gains["gains.pid.integral_limit"],
                                     gains["gains.integration_band"])
        self.derivative_filter = LowPass(gains["gains.pid.derivative_cutoff_hz"], 1.0 / dt, 1, (batch, 4))

    def update(self, e, de, saturated):
        return self.kp * e + self.integrator.update(e, self.dt, saturated) + self.kd * self.derivative_filter(de)


LAWS = {law.name: law for law in (PID, SlidingMode, AdaptiveSlidingMode, SlidingModeOffsetCancellation)}
CONTROLLERS = ("pid", "smc", "adaptive_smc", "smc_oc")
