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

from .config import Param
from .vehicle import ROTORS, RotorSet, Vehicle

STAND_SCHEMA = (
    Param("speeds", "float[]", [150.0, 200.0, 250.0, 300.0, 350.0, 400.0, 450.0, 500.0, 550.0, 600.0, 650.0, 700.0],
          "speed schedule of every rotor [rad/s]", low=1.0, high=1e4),
    Param("dwell", "float", 0.5, "time at each speed [s]", low=0.05, high=60.0),
    Param("sample_rate", "float", 50.0, "samples per second while settled [Hz]", low=1.0, high=1000.0),
    Param("speed_noise", "float", 0.5, "std of the tachometer [rad/s]", low=0.0, high=100.0),
    Param("thrust_noise", "float", 0.02, "std of the load cell's thrust [N]", low=0.0, high=10.0),
    Param("torque_noise", "float", 0.001, "std of the load cell's torque [N m]", low=0.0, high=1.0),
    Param("power_noise", "float", 0.2, "std of the power module [W]", low=0.0, high=100.0),
    Param("efficiency", "float", 1.0, "motor+ESC efficiency: electrical power = shaft power / efficiency",
          low=0.05, high=1.0),
    Param("voltage", "float", 12.0, "supply voltage the power module reports [V]", low=1.0, high=100.0),
)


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
        self.v, self.rotors, self.p, self.rng = vehicle, rotors, params, rng
        self.t = 0.0
        self.speed = np.zeros(ROTORS)
        self._next_sample = 0.0
        self.settle = 5.0 * vehicle.motor_time_constant
        self.duration = ROTORS * len(params["speeds"]) * params["dwell"]

    @property
    def done(self) -> bool:
        return self.t >= self.duration

    def command(self, t: float) -> tuple[int, float, float]:
        """(rotor index, commanded speed, time into the step) at time t; rotor -1 when finished."""
        step = int(t // self.p["dwell"])
        n = len(self.p["speeds"])
        if step >= ROTORS * n:
            return -1, 0.0, 0.0
        return step // n, self.p["speeds"][step % n], t - step * self.p["dwell"]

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
