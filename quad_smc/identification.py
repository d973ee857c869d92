"""Rotor identification: k_i from thrust vs speed, alpha_i from power vs speed.

Least squares through the origin on ``F = k w^2`` and ``P = alpha w^3``
(``P`` is the shaft power ``Q w``; electrical power also holds motor and ESC
losses, so pass ``efficiency`` when it is known). The result is written as a
ROS parameter file whose ``model.k`` / ``model.alpha`` the controller loads as
its rotor model.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError, Param, read_param_file, validate
from quad_sim.vehicle import ROTORS, RotorSet

MODEL_SCHEMA = (
    Param("model.k", "float[]", None, "identified lift coefficient per rotor [N s^2/rad^2]",
          low=0.0, high=1.0, length=ROTORS, low_open=True),
    Param("model.alpha", "float[]", None, "identified drag-torque coefficient per rotor [N m s^2/rad^2]",
          low=0.0, high=1.0, length=ROTORS, low_open=True),
)


@dataclass(frozen=True)
class Fit:
    """Least-squares fit y = c x^n through the origin."""

    coefficient: float
    stderr: float
    r2: float
    samples: int


def fit_through_origin(x: np.ndarray, y: np.ndarray) -> Fit:
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = x.size
    c = float(x @ y / (x @ x))
    resid = y - c * x
    dof = max(n - 1, 1)
    stderr = float(np.sqrt((resid @ resid) / dof / (x @ x)))
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = float(1.0 - (resid @ resid) / ss_tot) if ss_tot > 0 else 1.0
    return Fit(c, stderr, r2, n)


def fit_rotor(speed: np.ndarray, thrust: np.ndarray, power: np.ndarray, efficiency: float = 1.0):
    """(k fit, alpha fit) for one rotor from speed [rad/s], thrust [N] and power [W]."""
    speed = np.asarray(speed, float)
    return (fit_through_origin(speed ** 2, thrust),
            fit_through_origin(speed ** 3, np.asarray(power, float) * efficiency))


def load_rotor_model(path: str | Path) -> RotorSet:
    """Read ``model.k`` and ``model.alpha`` from an identified-coefficients file."""
    pf = read_param_file(path, ["attitude_controller", "simulator"])
    values = {k: v for k, v in pf.values.items() if k.startswith("model.")}
    v = validate(MODEL_SCHEMA, values, pf.where)
    return RotorSet(np.array(v["model.k"]), np.array(v["model.alpha"]))
