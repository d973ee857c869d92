"""Sensor models: IMU (REP-145), downward sonar (REP-117) and motion-capture odometry.

All noise comes from one ``numpy.random.Generator`` owned by :class:`Sensors`,
so one seed gives bit-identical runs. Defaults follow the paper where it gives
a figure (angle noise variance 0.34 deg^2, read as applying to the gyro in
deg^2/s^2 too); the other figures are typical of small MEMS and ultrasonic
parts and are ours (see ``config/simulator.yaml``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numba import njit

from .config import Param, package_share, read_param_file, validate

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
        return self.with_noise_scaled(0.0)

    def with_noise_scaled(self, factor: float) -> "SensorConfig":
        """Every noise standard deviation times ``factor`` (biases and rates kept)."""
        scaled = {f.name: getattr(self, f.name) * factor for f in fields(self) if "noise" in f.name}
        return SensorConfig(**{**self.__dict__, **scaled})


class _Channels:
    """The noise channels of one sensor: their standard deviations (worked out once), which of them are
    noisy, and a draw buffer (channels, N, *per_vehicle) kept for a batch of N."""

    def __init__(self, std, per_vehicle: tuple = (3,)):
        self.std = np.array(std, float)
        self.noisy = self.std > 0
        self.all_noisy, self.any_noisy = bool(self.noisy.all()), bool(self.noisy.any())
        self.noisy_count, self.per_vehicle = int(self.noisy.sum()), per_vehicle
        self._buf = np.zeros((self.std.shape[0], 0) + per_vehicle)

    def buffer(self, n: int) -> np.ndarray:
        if self._buf.shape[1] != n:
            self._buf = np.zeros((self.std.shape[0], n) + self.per_vehicle)
        return self._buf



class NormalStream:
    """One generator's standard normal draws, handed out from a block drawn ahead: the numbers, in their order,
    that drawing each where it is needed gives (a numpy Generator draws every normal on its own: ``n`` draws
    of one are one draw of ``n``), for one generator call per block."""

    def __init__(self, rng: np.random.Generator, size: int = 1024):
        self.rng, self.block, self.at = rng, np.empty(size), size      # at: the next number to hand out

    @property
    def size(self) -> int:
        return self.block.shape[0]

    def take(self, count: int) -> np.ndarray:
        """The next ``count`` numbers (a view, good until the next call; more than a block: a new array)."""
        if count > self.size:                   # a large batch: the block's rest, then straight from the generator
            out = np.concatenate([self.block[self.at:], self.rng.standard_normal(count - (self.size - self.at))])
            self.at = self.size
            return out
        at = self.reserve(count)
        return self.block[at:at + count]

    def reserve(self, count: int) -> int:
        """Where in the block the next ``count`` numbers (at most a block) start, the block refilled first when
        they would run past its end; they count as handed out (a compiled caller reads them there)."""
        if self.at + count > self.size:
            self.refill()
        at, self.at = self.at, self.at + count
        return at

    def refill(self) -> None:
        """The numbers not yet handed out to the block's start, the rest of it drawn anew."""
        rest = self.size - self.at
        self.block[:rest] = self.block[self.at:].copy()
        self.rng.standard_normal(out=self.block[rest:])
        self.at = 0

    def adopt(self, block: np.ndarray) -> None:
        """Hand out from ``block`` (a view of a caller's buffer, quad_sim.fused) from now on, the numbers not
        yet handed out carried over to its end."""
        rest = self.size - self.at
        if rest > block.shape[0]:
            raise ValueError(f"NormalStream: {rest} numbers to carry into a block of {block.shape[0]}")
        block[block.shape[0] - rest:] = self.block[self.at:]
        self.block, self.at = block, block.shape[0] - rest


class Sensors:
    """Samples the sensors of a batch of vehicles from the plant's true state.

    ``rng`` one generator for the whole batch, or one per vehicle (a fleet: each vehicle's noise its own, so
    adding a vehicle leaves the others' noise as it was); a vehicle alone draws the same numbers from its
    generator either way.
    """

    def __init__(self, config: SensorConfig, gravity: float, rng: np.random.Generator | list[np.random.Generator]):
        self.config, self.gravity = config, gravity
        self.rngs = list(rng) if isinstance(rng, (list, tuple)) else None
        self.rng = self.rngs[0] if self.rngs else rng
        self.stream = NormalStream(rng) if self.rngs is None else None       # the one generator's draws
        self._gyro_bias = np.radians(np.asarray(config.gyro_bias_deg_s, float))
        self._accel_bias = np.asarray(config.accel_bias, float)
        c = config
        # The standard deviations per noise channel, worked out once: the kernels scale the draws by them.
        self._imu_noise = _Channels([np.radians(c.angle_noise_deg), np.radians(c.gyro_noise_deg_s), c.accel_noise])
        self._odom_noise = _Channels([c.odom_position_noise, np.radians(c.odom_angle_noise_deg), c.odom_velocity_noise,
                                      np.radians(c.odom_rate_noise_deg_s)])
        self._sonar_noise = _Channels([c.sonar_noise], per_vehicle=())

    def _draws(self, n: int, channels: "_Channels") -> np.ndarray:
        """Standard normal draws (channels, n, ...) for the noisy channels, zeros for the others, into the
        channels' buffer, which the next call overwrites; the kernels scale them by ``channels.std``.

        The same numbers, in the same order, as one ``(n, ...)`` draw per noisy channel.
        """
        out = channels.buffer(n)
        if self.rngs is not None:
            if channels.any_noisy:
                for row, rng in enumerate(self._row_rngs(n)):
                    out[channels.noisy, row] = rng.standard_normal((channels.noisy_count,) + out.shape[2:])
        elif channels.all_noisy:
            out.reshape(-1)[:] = self.stream.take(out.size)
        elif channels.any_noisy:
            shape = (channels.noisy_count,) + out.shape[1:]
            out[channels.noisy] = self.stream.take(int(np.prod(shape))).reshape(shape)
        return out

    def _row_rngs(self, n: int) -> list[np.random.Generator]:
        if len(self.rngs) != n:
            raise ValueError(f"Sensors: {len(self.rngs)} generators (one per vehicle) for a batch of {n}")
        return self.rngs

    def normal(self, n: int, shape: tuple = ()) -> np.ndarray:
        """Standard normal draws (n, *shape) from the noise stream (each vehicle's from its own)."""
        if self.rngs is None:
            return self.stream.take(n * int(np.prod(shape))).reshape((n, *shape)).copy()
        return np.stack([rng.standard_normal(shape) for rng in self._row_rngs(n)])

    def imu(self, state: np.ndarray, accel_world: np.ndarray):
        """Orientation (N,4), body rates (N,3) [rad/s], specific force (N,3) [m/s^2].

        The specific force includes gravity (REP-145): at rest it reads +g on body z.
        """
        n = state.shape[0]
        q, rates, f = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
        _imu(state, np.ascontiguousarray(accel_world, dtype=float), self.gravity, self._gyro_bias,
             self._accel_bias, self._draws(n, self._imu_noise), self._imu_noise.std, q, rates, f, np.empty(3))
        return q, rates, f

    def sonar(self, state: np.ndarray) -> np.ndarray:
        """Range along the body's down axis to the ground (N,) [m].

        Grows with tilt as z / cos(tilt). Out-of-range readings follow REP-117:
        -inf below ``sonar_min_range``, +inf beyond ``sonar_max_range`` or with
        no echo (ground outside the cone's axis, e.g. inverted).
        """
        c, n = self.config, state.shape[0]
        out = np.empty(n)        # a noiseless channel draws nothing (cheap noiseless runs)
        _sonar(state, self._draws(n, self._sonar_noise)[0], float(c.sonar_noise), float(c.sonar_min_range),
               float(c.sonar_max_range), out)
        return out

    def odometry(self, state: np.ndarray):
        """Position (N,3), orientation (N,4), body linear velocity (N,3), body rates (N,3).

        Velocities are in the child frame (base_link), as nav_msgs/Odometry expects.
        """
        n = state.shape[0]
        pos, q, v_body, rates = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
        _odometry(state, self._draws(n, self._odom_noise), self._odom_noise.std, pos, q, v_body, rates)
        return pos, q, v_body, rates


# Kernels over the batch (numba): state columns 0:3 position, 3:6 velocity, 6:10 quaternion, 10:13 rates.

@njit(cache=True)
def _noisy_attitude(state, n, draws, std, q):
    """The attitude with ``draws`` (3,) times ``std`` added to its roll, pitch, yaw, as a quaternion into ``q``."""
    w, x, y, z = state[n, 6], state[n, 7], state[n, 8], state[n, 9]
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)) + draws[0] * std
    pitch = math.asin(min(1.0, max(-1.0, 2.0 * (w * y - z * x)))) + draws[1] * std
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) + draws[2] * std
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@njit(cache=True)
def _to_body(state, n, v, out):
    """``out`` = R^T v: a world vector in the body frame (R body to world, from the quaternion)."""
    w, x, y, z = state[n, 6], state[n, 7], state[n, 8], state[n, 9]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y + w * z) * v[1] + 2 * (x * z - w * y) * v[2]
    out[1] = 2 * (x * y - w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z + w * x) * v[2]
    out[2] = 2 * (x * z + w * y) * v[0] + 2 * (y * z - w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]


# ``draws`` (channels, N, 3) are standard normal, ``std`` (channels,) their scale: noise = draws * std.

@njit(cache=True)
def _imu(state, accel, gravity, gyro_bias, accel_bias, draws, std, q, rates, f, f_world):
    """``f_world`` (3,): work space."""
    for n in range(state.shape[0]):
        if std[0] > 0:
            _noisy_attitude(state, n, draws[0, n], std[0], q[n])
        else:
            q[n] = state[n, 6:10]
        f_world[0], f_world[1], f_world[2] = accel[n, 0], accel[n, 1], accel[n, 2] + gravity
        _to_body(state, n, f_world, f[n])
        for j in range(3):
            rates[n, j] = state[n, 10 + j] + gyro_bias[j] + draws[1, n, j] * std[1]
            f[n, j] = f[n, j] + accel_bias[j] + draws[2, n, j] * std[2]


@njit(cache=True)
def _sonar(state, draws, std, min_range, max_range, out):
    """Range along body -z to the plane z = 0 (cos of the tilt from the quaternion), REP-117's +-inf."""
    for n in range(state.shape[0]):
        x, y = state[n, 7], state[n, 8]
        cos_tilt = 1 - 2 * (x * x + y * y)
        true_range = state[n, 2] / cos_tilt if cos_tilt > 1e-3 else np.inf
        reading = true_range + draws[n] * std if std > 0 else true_range + 0.0
        if true_range < min_range:
            reading = -np.inf
        if true_range > max_range:
            reading = np.inf
        out[n] = reading


@njit(cache=True)
def _odometry(state, draws, std, pos, q, v_body, rates):
    for n in range(state.shape[0]):
        if std[1] > 0:
            _noisy_attitude(state, n, draws[1, n], std[1], q[n])
        else:
            q[n] = state[n, 6:10]
        _to_body(state, n, state[n, 3:6], v_body[n])
        for j in range(3):
            pos[n, j] = state[n, j] + draws[0, n, j] * std[0]
            v_body[n, j] = v_body[n, j] + draws[2, n, j] * std[2]
            rates[n, j] = state[n, 10 + j] + draws[3, n, j] * std[3]


def load_sensor_config(path: str | Path | None = None) -> SensorConfig:
    """The simulator's sensor settings (``sensors.*`` of ``config/simulator.yaml`` by default)."""
    pf = read_param_file(path or package_share() / "config" / "simulator.yaml", ["simulator"])
    values = validate(SENSOR_SCHEMA, pf.values, pf.where, prefix="sensors.", allow_unknown=True)
    return SensorConfig.from_values(values)
