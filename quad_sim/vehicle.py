"""The vehicle description: one YAML file per quadrotor, read by every tool.

A file holds the frame (mass, inertias, geometry), the motors (lag, speed
limits), the *nominal* rotor coefficients a controller assumes, and named
rotor sets (``identical``, ``nonidentical``, ...) that the simulator may take
as its truth. Rotors are numbered counter-clockwise seen from above, rotor 1
at the front arm for "+" and front-left of the nose for "x"; ``spin`` is +1
for a rotor turning counter-clockwise seen from above (angular momentum +z).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError, Param, config_path, read_param_file, validate

FRAMES = {"plus": (0.0, 90.0, 180.0, 270.0), "x": (45.0, 135.0, 225.0, 315.0)}
ROTORS = 4
ROTOR_NAMES = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")   # the motors' joint names, in rotor order

VEHICLE_SCHEMA = (
    Param("name", "str", None, "short name of the vehicle"),
    Param("mass", "float", None, "total mass [kg]", low=0.0, high=100.0, low_open=True),
    Param("inertia", "float[]", None, "principal inertias Ix, Iy, Iz about body x, y, z [kg m^2]",
          low=0.0, high=100.0, length=3, low_open=True),
    Param("gravity", "float", 9.81, "gravitational acceleration [m/s^2]", low=0.0, high=30.0),
    Param("frame", "str", None, "rotor layout: plus, x, or custom (give arm_angles_deg)",
          choices=("plus", "x", "custom")),
    Param("arm_length", "float", None, "distance rotor hub to centre of mass [m]",
          low=0.0, high=5.0, low_open=True),
    Param("arm_angles_deg", "float[]", [], "custom frame only: arm angles from body +x, CCW [deg]",
          low=-360.0, high=360.0),
    Param("spin", "int[]", None, "spin of each rotor: +1 counter-clockwise seen from above, -1 clockwise",
          low=-1, high=1, length=ROTORS),
    Param("rotor_inertia", "float", None, "inertia of one rotor with motor bell about its axis [kg m^2]",
          low=0.0, high=1.0),
    Param("motor_time_constant", "float", None, "first-order motor lag [s] (0 = instant)", low=0.0, high=1.0),
    Param("rotor_speed_min", "float", None, "lowest commanded rotor speed while armed [rad/s]",
          low=0.0, high=1e4),
    Param("rotor_speed_max", "float", None, "highest rotor speed [rad/s]", low=0.0, high=1e4, low_open=True),
    Param("body_drag", "float[]", [0.0, 0.0, 0.0], "linear body drag per body axis [N s/m]",
          low=0.0, high=100.0, length=3),
    Param("h_force", "float", 0.0, "rotor H-force coefficient: in-plane drag per rotor [N s/(m rad)]",
          low=0.0, high=1.0),
    Param("motor_power_max", "float", 0.0, "rated motor output power [W] (informative)", low=0.0, high=1e5),
    Param("nominal.k", "float", None, "nominal lift coefficient k [N s^2/rad^2]", low=0.0, high=1.0, low_open=True),
    Param("nominal.alpha", "float", None, "nominal drag-torque coefficient alpha [N m s^2/rad^2]",
          low=0.0, high=1.0, low_open=True),
)
ROTOR_SET_SCHEMA = (
    Param("k", "float[]", None, "lift coefficient of each rotor [N s^2/rad^2]", low=0.0, high=1.0,
          length=ROTORS, low_open=True),
    Param("alpha", "float[]", None, "drag-torque coefficient of each rotor [N m s^2/rad^2]", low=0.0,
          high=1.0, length=ROTORS, low_open=True),
)


@dataclass(frozen=True)
class RotorSet:
    """Per-rotor lift and drag coefficients (shape (4,) each)."""

    k: np.ndarray
    alpha: np.ndarray


@dataclass(frozen=True)
class Vehicle:
    name: str
    mass: float
    inertia: np.ndarray            # (3,)
    gravity: float
    frame: str
    arm_length: float
    positions: np.ndarray          # (4, 3) rotor hubs in the body frame [m]
    spin: np.ndarray               # (4,) +1 / -1
    rotor_inertia: float
    motor_time_constant: float
    rotor_speed_min: float
    rotor_speed_max: float
    body_drag: np.ndarray          # (3,)
    h_force: float
    nominal: RotorSet
    rotor_sets: dict[str, RotorSet] = field(default_factory=dict)
    source: str = ""

    def rotor_set(self, name: str) -> RotorSet:
        if name == "nominal":
            return self.nominal
        if name not in self.rotor_sets:
            raise ConfigError(f"{self.source}: vehicle '{self.name}' has no rotor set '{name}' "
                              f"(has: nominal, {', '.join(sorted(self.rotor_sets))})")
        return self.rotor_sets[name]

    def hover_speed(self, k: np.ndarray | float | None = None) -> float:
        """Rotor speed at which four rotors of lift coefficient k carry the weight."""
        k_mean = float(np.mean(self.nominal.k if k is None else k))
        return float(np.sqrt(self.mass * self.gravity / (ROTORS * k_mean)))


def rotor_positions(frame: str, arm_length: float, angles_deg=()) -> np.ndarray:
    angles = np.radians(np.asarray(FRAMES.get(frame, angles_deg), dtype=float))
    return np.stack([arm_length * np.cos(angles), arm_length * np.sin(angles), np.zeros_like(angles)], axis=1)


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load and validate a vehicle file (short name like ``large`` or a path)."""
    path = config_path("vehicles", str(name_or_path))
    pf = read_param_file(path)
    values = {k: v for k, v in pf.values.items() if k.startswith("vehicle.")}
    sets = sorted({k.split(".")[2] for k in values if k.startswith("vehicle.rotor_sets.") and k.count(".") >= 3})
    plain = {k: v for k, v in values.items() if not k.startswith("vehicle.rotor_sets.")}
    v = validate(VEHICLE_SCHEMA, plain, pf.where, prefix="vehicle.")
    if v["frame"] == "custom" and len(v["arm_angles_deg"]) != ROTORS:
        raise ConfigError(f"{pf.where('vehicle.arm_angles_deg')}: parameter 'vehicle.arm_angles_deg': "
                          f"frame 'custom' needs {ROTORS} arm angles, got {v['arm_angles_deg']!r}")
    if any(s == 0 for s in v["spin"]) or sum(v["spin"]) != 0:
        raise ConfigError(f"{pf.where('vehicle.spin')}: parameter 'vehicle.spin': expected two +1 and "
                          f"two -1 (the yaw torques must balance), got {v['spin']!r}")
    if v["rotor_speed_min"] >= v["rotor_speed_max"]:
        raise ConfigError(f"{pf.where('vehicle.rotor_speed_min')}: parameter 'vehicle.rotor_speed_min' "
                          f"({v['rotor_speed_min']:g}) must be below rotor_speed_max ({v['rotor_speed_max']:g})")
    rotor_sets = {}
    for name in sets:
        prefix = f"vehicle.rotor_sets.{name}."
        rs = validate(ROTOR_SET_SCHEMA, values, pf.where, prefix=prefix)
        rotor_sets[name] = RotorSet(np.array(rs["k"]), np.array(rs["alpha"]))
    nominal = RotorSet(np.full(ROTORS, v["nominal.k"]), np.full(ROTORS, v["nominal.alpha"]))
    vehicle = Vehicle(
        name=v["name"], mass=v["mass"], inertia=np.array(v["inertia"]), gravity=v["gravity"],
        frame=v["frame"], arm_length=v["arm_length"],
        positions=rotor_positions(v["frame"], v["arm_length"], v["arm_angles_deg"]),
        spin=np.array(v["spin"], dtype=float), rotor_inertia=v["rotor_inertia"],
        motor_time_constant=v["motor_time_constant"], rotor_speed_min=v["rotor_speed_min"],
        rotor_speed_max=v["rotor_speed_max"], body_drag=np.array(v["body_drag"]), h_force=v["h_force"],
        nominal=nominal, rotor_sets=rotor_sets, source=str(path))
    thrust_max = float(np.min(np.concatenate([nominal.k, *[r.k for r in rotor_sets.values()]]))) \
        * ROTORS * v["rotor_speed_max"] ** 2
    if thrust_max <= v["mass"] * v["gravity"]:
        raise ConfigError(f"{pf.where('vehicle.rotor_speed_max')}: parameter 'vehicle.rotor_speed_max': "
                          f"{v['rotor_speed_max']:g} rad/s gives {thrust_max:.2f} N of thrust, which cannot "
                          f"lift {v['mass']:g} kg")
    return vehicle
