"""A thrust stand: the vehicle held fixed, each rotor swept through a speed schedule.

Rotor ``i`` at speed ``w`` pushes ``k_i w^2`` and resists with ``alpha_i w^2``;
the stand reports the speed (tachometer), the thrust and reaction torque
(load cell) and the electrical power ``alpha_i w^3 / efficiency`` (power
module), each with Gaussian noise. The motor lag is simulated; samples are
taken only once the rotor has settled at each step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ConfigError, Param
from .vehicle import ROTORS, RotorSet, Vehicle

# Defaults relative to the vehicle, so the stand suits a 30 g and a 10 kg vehicle alike: the schedule
# spans 20-93 % of rotor_speed_max (150-700 rad/s on the large vehicle) and each instrument's noise
# is a share of the largest value it reads at rotor_speed_max (0.5 rad/s, 0.02 N, 0.001 N m and
# 0.2 W on the large vehicle). A value given (>= 0) is used as it is.
AUTO_SCHEDULE = (0.2, 0.9333, 12)       # first and last speed as a share of rotor_speed_max, steps
AUTO_NOISE = {"speed_noise": 0.00067, "thrust_noise": 0.0025, "torque_noise": 0.0075, "power_noise": 0.002}

STAND_SCHEMA = (
    Param("speeds", "float[]", [], "speed schedule of every rotor [rad/s]; empty: 12 speeds from 20 to 93 % "
          "of the vehicle's rotor_speed_max", low=1.0, high=1e4),
    Param("dwell", "float", 0.5, "time sampled at each speed once the rotor settled (a step lasts 5 motor time "
          "constants more) [s]", low=0.05, high=60.0),
    Param("sample_rate", "float", 50.0, "samples per second while settled [Hz]", low=1.0, high=1000.0),
    Param("speed_noise", "float", -1.0, "std of the tachometer [rad/s]; -1: 0.067 % of rotor_speed_max",
          low=-1.0, high=100.0),
    Param("thrust_noise", "float", -1.0, "std of the load cell's thrust [N]; -1: 0.25 % of a rotor's thrust at "
          "rotor_speed_max", low=-1.0, high=1000.0),
    Param("torque_noise", "float", -1.0, "std of the load cell's torque [N m]; -1: 0.75 % of a rotor's torque "
          "at rotor_speed_max", low=-1.0, high=100.0),
    Param("power_noise", "float", -1.0, "std of the power module [W]; -1: 0.2 % of a rotor's shaft power at "
          "rotor_speed_max", low=-1.0, high=1e4),
    Param("efficiency", "float", 1.0, "motor+ESC efficiency: electrical power = shaft power / efficiency",
          low=0.05, high=1.0),
    Param("voltage", "float", 12.0, "supply voltage the power module reports [V]", low=1.0, high=100.0),
)


def resolve_stand_params(vehicle: Vehicle, params: dict) -> dict:
    """``params`` with the automatic (vehicle-relative) schedule and noise levels filled in."""
    out = dict(params)
    w_max = vehicle.rotor_speed_max
    if not out["speeds"]:
        first, last, steps = AUTO_SCHEDULE
        out["speeds"] = [round(w_max * f, 3) for f in np.linspace(first, last, steps)]
    k, alpha = float(np.mean(vehicle.nominal.k)), float(np.mean(vehicle.nominal.alpha))
    largest = {"speed_noise": w_max, "thrust_noise": k * w_max ** 2, "torque_noise": alpha * w_max ** 2,
               "power_noise": alpha * w_max ** 3}
    for key, share in AUTO_NOISE.items():
        if out[key] == -1.0:
            out[key] = share * largest[key]
        elif out[key] < 0:          # the schema's range takes [-1, 0): only -1 means automatic
            raise ConfigError(f"parameter 'test_stand.{key}': expected -1 (automatic) or at least 0, "
                              f"got {out[key]:g}")
    return out


@dataclass(frozen=True)
class StandSample:
    rotor: int          # 1-based
    speed: float        # rad/s
    thrust: float       # N
    torque: float       # N m
    power: float        # W (electrical)


class TestStand:
    """Steps through the schedule; ``advance(dt)`` returns the samples taken during ``dt``."""

    __test__ = False  # not a pytest class

    def __init__(self, vehicle: Vehicle, rotors: RotorSet, params: dict, rng: np.random.Generator):
        self.v, self.rotors, self.rng = vehicle, rotors, rng
        self.p = resolve_stand_params(vehicle, params)
        self.t = 0.0
        self.speed = np.zeros(ROTORS)
        self._next_sample = 0.0
        self.settle = 5.0 * vehicle.motor_time_constant
        self.step_time = self.settle + self.p["dwell"]    # a slow motor settles first, then is sampled
        self.duration = ROTORS * len(self.p["speeds"]) * self.step_time

    @property
    def done(self) -> bool:
        return self.t >= self.duration

    def command(self, t: float) -> tuple[int, float, float]:
        """(rotor index, commanded speed, time into the step) at time t; rotor -1 when finished."""
        step = int(t // self.step_time)
        n = len(self.p["speeds"])
        if step >= ROTORS * n:
            return -1, 0.0, 0.0
        return step // n, self.p["speeds"][step % n], t - step * self.step_time

    def advance(self, dt: float) -> list[StandSample]:
        rotor, target, into = self.command(self.t)
        cmd = np.zeros(ROTORS)
        if rotor >= 0:
            cmd[rotor] = min(target, self.v.rotor_speed_max)
        tau = self.v.motor_time_constant
        self.speed = cmd if tau <= 0 else cmd + (self.speed - cmd) * np.exp(-dt / tau)
        self.t += dt
        out = []
        if rotor >= 0 and into >= self.settle and self.t >= self._next_sample:
            self._next_sample = self.t + 1.0 / self.p["sample_rate"]
            w = float(self.speed[rotor])
            k, alpha, noise = self.rotors.k[rotor], self.rotors.alpha[rotor], self.rng.standard_normal(4)
            out.append(StandSample(rotor + 1, w + self.p["speed_noise"] * noise[0],
                                   k * w * w + self.p["thrust_noise"] * noise[1],
                                   alpha * w * w + self.p["torque_noise"] * noise[2],
                                   alpha * w ** 3 / self.p["efficiency"] + self.p["power_noise"] * noise[3]))
        return out
