"""Controller gains: schema and loading from ``config/controllers/<vehicle>.yaml``.

Per-axis gains are lists ``[roll, pitch, yaw, altitude]``. All SMC variants
share ``smc.lambda``, ``smc.M`` and ``smc.boundary_layer`` (the paper's rule
for a fair comparison); ``smc_oc`` adds ``C``, ``adaptive_smc`` its
adaptation, and ``pid`` has its own gains.
"""
from __future__ import annotations

from pathlib import Path

from quad_sim.config import Param, config_path, package_share, read_param_file, validate

from .laws import CONTROLLERS

NODE = "attitude_controller"
DEFAULT_GAINS = "default"    # config/controllers/default.yaml: for a vehicle without gains of its own


def _axes(name, description, low=0.0, high=1e4, low_open=False):
    return Param(name, "float[]", None, description + " [roll, pitch, yaw, altitude]", low=low, high=high,
                 length=4, low_open=low_open)


GAIN_SCHEMA = (
    Param("controller", "str", "smc_oc", "control law", choices=CONTROLLERS),
    _axes("gains.smc.lambda", "sliding-surface slope lambda [1/s]", low_open=True),
    _axes("gains.smc.M", "switching (chattering) gain M [rad/s^2 | m/s^2]", low_open=True),
    _axes("gains.smc.boundary_layer", "boundary-layer width Phi of sat(s/Phi), 0 = sign [rad/s | m/s]"),
    _axes("gains.smc_oc.C", "offset-cancellation constant C [1/s^3]"),
    _axes("gains.smc_oc.integral_limit", "largest |C int e| (anti-windup) [rad/s^2 | m/s^2]"),
    _axes("gains.adaptive_smc.gamma", "adaptation rate of M [1/s^2 per unit of s]"),
    _axes("gains.adaptive_smc.M_max", "cap of the adapted M [rad/s^2 | m/s^2]", low_open=True),
    _axes("gains.adaptive_smc.dead_zone", "no adaptation while |s| is below this [rad/s | m/s]"),
    _axes("gains.pid.kp", "proportional gain [1/s^2]"),
    _axes("gains.pid.ki", "integral gain [1/s^3]"),
    _axes("gains.pid.kd", "derivative gain [1/s]"),
    _axes("gains.pid.integral_limit", "largest |ki int e| (anti-windup) [rad/s^2 | m/s^2]"),
    Param("gains.pid.derivative_cutoff_hz", "float", 20.0, "cutoff of the PID derivative filter [Hz]",
          low=0.1, high=250.0),
    _axes("gains.integration_band", "integrals run only while |e| is below this [rad | m]", low_open=True),
    Param("filter.enabled", "bool", True, "low-pass filter the IMU attitude and rates"),
    Param("filter.order", "int", 2, "low-pass filter order (1 or 2)", low=1, high=2),
    Param("filter.cutoff_ratio", "float", 0.05, "filter cutoff as a fraction of the IMU rate",
          low=0.001, high=0.45),
    Param("altitude_observer_bandwidth", "float", 6.0,
          "bandwidth of the sonar/accelerometer altitude observer [rad/s]", low=0.1, high=50.0),
    Param("altitude_source", "str", "sonar", "what corrects the altitude observer: sonar (the paper's), "
          "odometry (its z: above a ranger's reach, or without one), or fused (both)",
          choices=("sonar", "odometry", "fused")),
)


def gains_file(vehicle_name: str) -> Path:
    """The shipped gains of a vehicle: ``config/controllers/<name>.yaml``, else the default gains.

    The laws give axis accelerations that the controller scales by the vehicle's own mass and
    inertias, so one set of gains flies vehicles of any size; a vehicle file without a gains file
    of its name (any vehicle of a user's) takes ``default.yaml``. :func:`uses_default_gains` tells.
    """
    folder = package_share() / "config" / "controllers"
    own = folder / f"{vehicle_name}.yaml"
    return own if own.is_file() else folder / f"{DEFAULT_GAINS}.yaml"


def uses_default_gains(vehicle_name: str) -> bool:
    return gains_file(vehicle_name).stem == DEFAULT_GAINS and vehicle_name != DEFAULT_GAINS


def load_gains(vehicle_name_or_path: str | Path, overrides: dict | None = None) -> dict:
    """Validated gains from a gains file (a shipped name such as ``large`` or ``default``, or a path),
    with optional overrides."""
    pf = read_param_file(config_path("controllers", str(vehicle_name_or_path)), [NODE])
    values = {k: v for k, v in pf.values.items() if k.split(".")[0] in
              {p.name.split(".")[0] for p in GAIN_SCHEMA}}
    values.update(overrides or {})
    return validate(GAIN_SCHEMA, values, pf.where)
