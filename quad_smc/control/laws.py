"""The four control laws, each over the axes (roll, pitch, yaw, altitude) at once.

A law turns the tracking error ``e = reference - measurement`` and its rate
into the acceleration each axis should have (rad/s^2, or m/s^2 for altitude);
:mod:`quad_smc.control.controller` turns that into thrust and torques with the model.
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
from numba import njit

from .filters import LowPass

AXES = ("roll", "pitch", "yaw", "altitude")


# Kernels over the batch (numba): for one vehicle numpy's per-call cost would be most of the step.

@njit(cache=True)
def _integrate(e, dt, saturated, value, gain, limit, band, a):
    """Anti-windup integral step in place on ``value``; adds ``gain * value`` to ``a``."""
    for n in range(e.shape[0]):
        for j in range(4):
            x = value[n, j]
            growing = saturated[n] and e[n, j] * x > 0
            if abs(e[n, j]) < band[j] and not growing:
                x += e[n, j] * dt
            x = min(max(x, -limit[j]), limit[j])
            value[n, j] = x
            a[n, j] += gain[j] * x


@njit(cache=True)
def _sliding(e, de, lam, M, phi, s, a):
    """s = de + lambda e; a = lambda de + M sat(s / Phi) (sign for Phi = 0)."""
    for n in range(e.shape[0]):
        for j in range(4):
            sj = de[n, j] + lam[j] * e[n, j]
            s[n, j] = sj
            if phi[j] > 0:
                sw = min(max(sj / phi[j], -1.0), 1.0)
            else:
                sw = 1.0 if sj > 0 else (-1.0 if sj < 0 else 0.0)
            a[n, j] = lam[j] * de[n, j] + M[n, j] * sw


@njit(cache=True)
def _adapt(s, dead_zone, gamma, dt, saturated, M, M_min, M_max):
    """dM/dt = gamma |s| outside the dead zone and while not saturated, M in [M_min, M_max], in place."""
    for n in range(s.shape[0]):
        for j in range(4):
            grow = gamma[j] * abs(s[n, j]) * dt if abs(s[n, j]) > dead_zone[j] and not saturated[n] else 0.0
            M[n, j] = min(max(M[n, j] + grow, M_min[n, j]), M_max[j])


def _rows(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


class Integrator:
    """Anti-windup integral of the error, (N, 4)."""

    def __init__(self, batch: int, gain: np.ndarray, output_limit: np.ndarray, band: np.ndarray):
        self.gain = _rows(gain)
        with np.errstate(divide="ignore"):
            self.limit = np.where(self.gain > 0, np.asarray(output_limit, float) / self.gain, 0.0)
        self.band = _rows(band)
        self.value = np.zeros((batch, 4))

    def row_state(self) -> list[np.ndarray]:
        return [self.value]

    def add_to(self, a: np.ndarray, e: np.ndarray, dt: float, saturated: np.ndarray) -> None:
        """One step of the integral; adds ``gain * int(e) dt`` to ``a`` (N, 4) in place."""
        _integrate(e, dt, np.ascontiguousarray(saturated, dtype=np.bool_), self.value, self.gain, self.limit,
                   self.band, a)


class SlidingMode:
    """Conventional SMC (``smc``)."""

    name = "smc"

    def __init__(self, gains: dict, batch: int, dt: float):
        self.lam = _rows(gains["gains.smc.lambda"])
        self.M = np.broadcast_to(np.asarray(gains["gains.smc.M"], float), (batch, 4)).copy()
        self.phi = _rows(gains["gains.smc.boundary_layer"])
        self.dt, self.batch = dt, batch
        self.integrator: Integrator | None = None
        self.s = np.zeros((batch, 4))
        self._a = np.zeros((batch, 4))      # the output, written in place on every update

    def row_state(self) -> list[np.ndarray]:
        """The law's arrays with a row per vehicle that an update changes (the switching gain M adapts)."""
        return [self.M, self.s, self._a, *(self.integrator.row_state() if self.integrator else ())]

    def update(self, e: np.ndarray, de: np.ndarray, saturated: np.ndarray) -> np.ndarray:
        _sliding(_rows(e), _rows(de), self.lam, self.M, self.phi, self.s, self._a)
        return self._a


class SlidingModeOffsetCancellation(SlidingMode):
    """SMC with offset cancellation (``smc_oc``): the paper's proposal."""

    name = "smc_oc"

    def __init__(self, gains: dict, batch: int, dt: float):
        super().__init__(gains, batch, dt)
        self.integrator = Integrator(batch, gains["gains.smc_oc.C"], gains["gains.smc_oc.integral_limit"],
                                     gains["gains.integration_band"])

    def update(self, e, de, saturated):
        a = super().update(e, de, saturated)
        self.integrator.add_to(a, _rows(e), self.dt, saturated)
        return a


class AdaptiveSlidingMode(SlidingMode):
    """SMC with the switching gain adapted online (``adaptive_smc``)."""

    name = "adaptive_smc"

    def __init__(self, gains: dict, batch: int, dt: float):
        super().__init__(gains, batch, dt)
        self.M_min = self.M.copy()
        self.gamma = _rows(gains["gains.adaptive_smc.gamma"])
        self.M_max = _rows(gains["gains.adaptive_smc.M_max"])
        self.dead_zone = _rows(gains["gains.adaptive_smc.dead_zone"])

    def update(self, e, de, saturated):
        a = super().update(e, de, saturated)
        _adapt(self.s, self.dead_zone, self.gamma, self.dt, np.ascontiguousarray(saturated, dtype=np.bool_),
               self.M, self.M_min, self.M_max)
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

    def row_state(self) -> list[np.ndarray]:
        return [*self.integrator.row_state(), *self.derivative_filter.row_state()]

    def update(self, e, de, saturated):
        a = self.kp * e + self.kd * self.derivative_filter(de)
        self.integrator.add_to(a, _rows(e), self.dt, saturated)
        return a


LAWS = {law.name: law for law in (PID, SlidingMode, AdaptiveSlidingMode, SlidingModeOffsetCancellation)}
CONTROLLERS = ("pid", "smc", "adaptive_smc", "smc_oc")
