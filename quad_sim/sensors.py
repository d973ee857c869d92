"""Sensor models: IMU (REP-145), downward sonar (REP-117) and motion-capture odometry.

All noise comes from one ``numpy.random.Generator`` owned by :class:`Sensors`,
so one seed gives bit-identical runs. Defaults follow the paper where it gives
a figure (angle noise variance 0.34 deg^2, read as applying to the gyro in
deg^2/s^2 too); the other figures are typical of small MEMS and ultrasonic
parts and are ours (see ``config/simulator.yaml``).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .config import Param, package_share, read_param_file, validate
from .dynamics import POS, QUAT, RATE, VEL
from .rotation import euler_to_quat, quat_to_euler, quat_to_matrix

PAPER_NOISE_STD = float(np.sqrt(0.34))   # deg (angles) and deg/s (rates)

SENSOR_SCHEMA = (
    Param("imu_rate", "float", 500.0, "IMU sample rate [Hz]", low=1.0, high=1000.0),
    Param("sonar_rate", "float", 50.0, "sonar sample rate [Hz]", low=1.0, high=200.0),
    Param("odom_rate", "float", 100.0, "odometry (motion capture) rate [Hz]", low=1.0, high=1000.0),
    Param("angle_noise_deg", "float", PAPER_NOISE_STD,
          "std of the IMU orientation noise per Euler angle [deg] (paper: variance 0.34)", low=0.0, high=30.0),
    Param("gyro_noise_deg_s", "float", PAPER_NOISE_STD, "std of the gyro noise [deg/s]", low=0.0, high=100.0),
    Param("gyro_bias_deg_s", "float[]", [0.0, 0.0, 0.0], "constant gyro bias [deg/s]", low=-100.0, high=100.0,
          length=3),
    Param("accel_noise", "float", 0.05, "std of the accelerometer noise [m/s^2]", low=0.0, high=10.0),
    Param("accel_bias", "float[]", [0.0, 0.0, 0.0], "constant accelerometer bias [m/s^2]", low=-10.0,
          high=10.0, length=3),
    Param("sonar_noise", "float", 0.01, "std of the sonar range noise [m]", low=0.0, high=1.0),
    Param("sonar_min_range", "float", 0.02, "sonar minimum range [m]", low=0.0, high=10.0),
    Param("sonar_max_range", "float", 4.0, "sonar maximum range [m]", low=0.0, high=50.0, low_open=True),
    Param("sonar_field_of_view_deg", "float", 30.0, "sonar cone full angle [deg]", low=0.0, high=180.0),
    Param("odom_position_noise", "float", 0.001, "std of the odometry position noise [m]", low=0.0, high=1.0),
    Param("odom_angle_noise_deg", "float", 0.1, "std of the odometry orientation noise [deg]", low=0.0,
          high=30.0),
    Param("odom_velocity_noise", "float", 0.01, "std of the odometry velocity noise [m/s]", low=0.0, high=10.0),
    Param("odom_rate_noise_deg_s", "float", 0.5, "std of the odometry angular-rate noise [deg/s]", low=0.0,
          high=100.0),
)


@dataclass(frozen=True)
class SensorConfig:
    imu_rate: float = 500.0
    sonar_rate: float = 50.0
    odom_rate: float = 100.0
    angle_noise_deg: float = PAPER_NOISE_STD
    gyro_noise_deg_s: float = PAPER_NOISE_STD
    gyro_bias_deg_s: tuple = (0.0, 0.0, 0.0)
    accel_noise: float = 0.05
    accel_bias: tuple = (0.0, 0.0, 0.0)
    sonar_noise: float = 0.01
    sonar_min_range: float = 0.02
    sonar_max_range: float = 4.0
    sonar_field_of_view_deg: float = 30.0
    odom_position_noise: float = 0.001
    odom_angle_noise_deg: float = 0.1
    odom_velocity_noise: float = 0.01
    odom_rate_noise_deg_s: float = 0.5

    @classmethod
    def from_values(cls, values: dict) -> "SensorConfig":
        names = {f.name for f in fields(cls)}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in names})

    def noiseless(self) -> "SensorConfig":
        zero = {f.name: 0.0 for f in fields(self) if "noise" in f.name}
        return SensorConfig(**{**self.__dict__, **zero})


class Sensors:
    """Samples the sensors of a batch of vehicles from the plant's true state."""

    def __init__(self, config: SensorConfig, gravity: float, rng: np.random.Generator):
        self.config, self.gravity, self.rng = config, gravity, rng
        self._gyro_bias = np.radians(np.asarray(config.gyro_bias_deg_s, float))
        self._accel_bias = np.asarray(config.accel_bias, float)

    def _noise(self, shape, std):
        # A noiseless channel draws nothing (cheap noiseless runs).
        return self.rng.standard_normal(shape) * std if std > 0 else 0.0

    def imu(self, state: np.ndarray, accel_world: np.ndarray):
        """Orientation (N,4), body rates (N,3) [rad/s], specific force (N,3) [m/s^2].

        The specific force includes gravity (REP-145): at rest it reads +g on body z.
        """
        c, n = self.config, state.shape[0]
        q = state[:, QUAT]
        if c.angle_noise_deg > 0:
            q = euler_to_quat(quat_to_euler(q) + self._noise((n, 3), np.radians(c.angle_noise_deg)))
        rates = state[:, RATE] + self._gyro_bias + self._noise((n, 3), np.radians(c.gyro_noise_deg_s))
        rot = quat_to_matrix(state[:, QUAT])
        f_world = accel_world + np.array([0.0, 0.0, self.gravity])
        f_body = np.einsum("nji,nj->ni", rot, f_world)
        f_body = f_body + self._accel_bias + self._noise((n, 3), c.accel_noise)
        return q, rates, f_body

    def sonar(self, state: np.ndarray) -> np.ndarray:
        """Range along the body's down axis to the ground (N,) [m].

        Grows with tilt as z / cos(tilt). Out-of-range readings follow REP-117:
        -inf below ``sonar_min_range``, +inf beyond ``sonar_max_range`` or with
        no echo (ground outside the cone's axis, e.g. inverted).
        """
        c = self.config
        rot = quat_to_matrix(state[:, QUAT])
        cos_tilt = rot[:, 2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            true_range = np.where(cos_tilt > 1e-3, state[:, 2] / cos_tilt, np.inf)
        reading = true_range + self._noise(true_range.shape, c.sonar_noise)
        reading = np.where(true_range < c.sonar_min_range, -np.inf, reading)
        return np.where(true_range > c.sonar_max_range, np.inf, reading)

    def odometry(self, state: np.ndarray):
        """Position (N,3), orientation (N,4), body linear velocity (N,3), body rates (N,3).

        Velocities are in the child frame (base_link), as nav_msgs/Odometry expects.
        """
        c, n = self.config, state.shape[0]
        pos = state[:, POS] + self._noise((n, 3), c.odom_position_noise)
        q = state[:, QUAT]
        if c.odom_angle_noise_deg > 0:
            q = euler_to_quat(quat_to_euler(q) + self._noise((n, 3), np.radians(c.odom_angle_noise_deg)))
        rot = quat_to_matrix(state[:, QUAT])
        v_body = np.einsum("nji,nj->ni", rot, state[:, VEL]) + self._noise((n, 3), c.odom_velocity_noise)
        rates = state[:, RATE] + self._noise((n, 3), np.radians(c.odom_rate_noise_deg_s))
        return pos, q, v_body, rates


def load_sensor_config(path: str | Path | None = None) -> SensorConfig:
    """The simulator's sensor settings (``sensors.*`` of ``config/simulator.yaml`` by default)."""
    pf = read_param_file(path or package_share() / "config" / "simulator.yaml", ["simulator"])
    values = validate(SENSOR_SCHEMA, pf.values, pf.where, prefix="sensors.", allow_unknown=True)
    return SensorConfig.from_values(values)
