"""A simulator step in one compiled call: the plant's step, the sensors due, their readings in the messages.

:meth:`.runtime.SimRuntime.samples` calls the sensor kernels one by one (:mod:`.sensors`) and hands back
arrays, which a node then packs field by field into its messages, and :meth:`~.runtime.SimRuntime.advance`
steps the plant in another call: for one vehicle most of that time was numba's dispatch and the Python
around it. :func:`_advance_and_sample` (``SimRuntime.advance_into``; :func:`_sample_into` without the plant's
step, ``SimRuntime.sample_into``) runs the same kernels (the same numbers, in the same order, from the same
noise draws) inside one compiled function and writes each reading at its place in a byte buffer the caller
laid out: a node's messages, whose bytes it then sends as they are, or plain arrays (:class:`Readings`).

Where a reading goes is a table of *slots*, a row per vehicle with a column per reading (the constants
below): an index into the buffer seen as float64 (the readings), float32 (the range) or int32 (a stamp's
seconds, its nanoseconds in the next one); -1 writes nothing. The buffer is native-endian; nothing else
here knows what a message is.

The kernels' inputs and outputs live in one :class:`StepArena` (the plant's state and the sensors' noise
draws too, the attributes that held them re-pointed at views of it), so the call takes three arrays and
allocates nothing.
"""
from __future__ import annotations

import sys

import numpy as np
from numba import njit

from .dynamics import _rk4_frame
from .samples import Sample
from .sensors import _imu, _odometry, _sonar

# What falls due (sample_into's ``due``): the IMU sample, the sonar, the odometry (with /tf and the motor speeds).
IMU, SONAR, ODOMETRY = 1, 2, 4

# The slots' columns. Stamps (int32 index of the seconds):
IMU_STAMP, SONAR_STAMP, ODOM_STAMP, TF_STAMP, MOTOR_STAMP = range(5)
IMU_Q, IMU_RATES, IMU_FORCE = 5, 9, 12          # orientation (w, x, y, z), body rates, specific force (float64)
RANGE = 15                                      # the sonar's range (float32)
ODOM_POSITION, ODOM_Q, ODOM_VELOCITY, ODOM_RATES = 16, 19, 23, 26    # float64
TF_POSITION, TF_Q = 29, 32                      # the odometry's pose again (float64)
MOTOR_SPEEDS = 36                               # rotor speeds [rad/s] (float64)
SLOTS = 40

NATIVE_LITTLE_ENDIAN = sys.byteorder == "little"   # the buffer's views are native; the wire is little-endian

# The arena of a batch of n, in order (fb offsets):
_HEAD = 32      # the constants: gyro bias 0:3, accel bias 3:6, IMU std 6:9, odom std 9:13, sonar std 13,
                # min range 14, max range 15, gravity 16; which channels are noisy (1.0): IMU 17:20, odom
                # 20:24, sonar 24
# then, per vehicle times n from _HEAD on: the noise draws of the IMU (9), the odometry (12) and the sonar
# (1), the readings (24), then a work vector (3), the plant's arrays (66 per vehicle) and its work space
_IMU_DRAWS, _ODOM_DRAWS, _SONAR_DRAWS, _READINGS, _PLANT = 0, 9, 21, 22, 46
_WORK = 7 * 17  # the integrator's work space (dynamics._rk4_batch)
_BLOCK = 32 * 22    # last, the noise stream's block per vehicle: 32 steps of every sensor's draws


@njit(cache=True, inline="always")
def _plant_at(n):
    """Where the plant's arrays start in the arena of a batch of ``n``."""
    return _HEAD + _PLANT * n + 3


@njit(cache=True, inline="always")
def _draws(fb, n):
    """The noise draws in the arena of a batch of ``n``, flat: the IMU's (3 channels of (n, 3)), the odometry's
    (4 of (n, 3)) and the sonar's (n)."""
    return (fb[_HEAD + _IMU_DRAWS * n:_HEAD + _ODOM_DRAWS * n], fb[_HEAD + _ODOM_DRAWS * n:_HEAD + _SONAR_DRAWS * n],
            fb[_HEAD + _SONAR_DRAWS * n:_HEAD + _READINGS * n])


@njit(cache=True, inline="always")
def _block_at(n):
    """Where the noise stream's block starts: after the plant's arrays and the work space."""
    return _plant_at(n) + 66 * n + _WORK


def arena_size(n: int) -> int:
    return _block_at(n) + _BLOCK * n


@njit(cache=True, inline="always")
def _take(fb, at, rows, cols):
    return fb[at:at + rows * cols].reshape((rows, cols)), at + rows * cols


@njit(cache=True, inline="always")
def _plant(fb, n):
    """The plant's arrays in the arena: state (n, 17), command (n, 4), lift and drag coefficients (n, 4),
    external wrench (n, 6), acceleration (n, 3), frame (28 n) and work space (7, 17)."""
    state, at = _take(fb, _plant_at(n), n, 17)
    command, at = _take(fb, at, n, 4)
    k, at = _take(fb, at, n, 4)
    alpha, at = _take(fb, at, n, 4)
    wrench, at = _take(fb, at, n, 6)
    accel, at = _take(fb, at, n, 3)
    frame = fb[at:at + 28 * n]
    work = fb[at + 28 * n:at + 28 * n + _WORK].reshape((7, 17))
    return state, command, k, alpha, wrench, accel, frame, work


@njit(cache=True, inline="always")
def _put_stamp(i4, at, sec, nanosec):
    if at >= 0:
        i4[at] = sec
        i4[at + 1] = nanosec


@njit(cache=True, inline="always")
def _put(f8, slots, first, values, count):
    for j in range(count):
        if slots[first + j] >= 0:
            f8[slots[first + j]] = values[j]


@njit(cache=True)
def _sample_into(fb, wire, slots, n, stamp_ns, due, at):
    """:func:`_sample_rows` on its own: the samples at the step the plant is at; ``at``: where their draws
    start in the arena's block of the noise stream (:meth:`StepArena.take`)."""
    state, _, _, _, _, accel, _, _ = _plant(fb, n)
    _sample_rows(state, accel, fb, wire, slots, stamp_ns, due, at)


@njit(cache=True)
def _advance_and_sample(fb, wire, slots, n, dt, steps, stamp_ns, due, at):
    """The plant's ``steps`` RK4 steps of ``dt`` in place (:func:`.dynamics._rk4_frame`, what
    :meth:`.Plant.step` calls), then :func:`_sample_rows` at the step reached: one call where there were two."""
    state, command, k, alpha, wrench, accel, frame, work = _plant(fb, n)
    _rk4_frame(state, command, k, alpha, wrench, frame, dt, steps, state, accel, work)
    _sample_rows(state, accel, fb, wire, slots, stamp_ns, due, at)


@njit(cache=True, inline="always")
def _fill(draws, channels, noisy, block, at):
    """Each noisy channel's part of ``draws`` (``channels`` equal parts, flat) from ``block`` on from ``at``,
    channel after channel (as :meth:`.Sensors._draws` fills them); the next place in the block."""
    size = draws.shape[0] // channels
    for c in range(channels):
        if noisy[c] > 0.0:
            for j in range(size):
                draws[c * size + j] = block[at]
                at += 1
    return at


@njit(cache=True, inline="always")
def _sample_rows(state, accel, fb, wire, slots, stamp_ns, due, at):
    """The samples ``due`` (IMU, SONAR, ODOMETRY bits) of every vehicle of ``state`` (N, 17), with ``accel``
    (N, 3) the plant's acceleration over the last step, stamped ``stamp_ns``: their noise taken from the
    arena's block of the noise stream from ``at`` on (sonar, odometry, IMU: the order
    :meth:`.SimRuntime.samples` draws in), the sensors' kernels on it, each reading into ``wire`` (uint8) at
    its slot of ``slots`` (N, SLOTS)."""
    n = state.shape[0]
    block = fb[_block_at(n):]
    f8, f4, i4 = wire.view(np.float64), wire.view(np.float32), wire.view(np.int32)
    sec, nanosec = stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000
    imu_flat, odom_flat, sonar_draws = _draws(fb, n)
    start = _HEAD + _READINGS * n
    readings = fb[start:start + 24 * n].reshape((n, 24))     # a row per vehicle: one reshape, then slices
    q, rates, force, pos = readings[:, 0:4], readings[:, 4:7], readings[:, 7:10], readings[:, 10:13]
    q_odom, velocity, rates_odom, distance = readings[:, 13:17], readings[:, 17:20], readings[:, 20:23], readings[:, 23]
    f_world = fb[start + 24 * n:start + 24 * n + 3]
    if due & SONAR:
        at = _fill(sonar_draws, 1, fb[24:25], block, at)
    if due & ODOMETRY:
        at = _fill(odom_flat, 4, fb[20:24], block, at)
    at = _fill(imu_flat, 3, fb[17:20], block, at)
    imu_draws, odom_draws = imu_flat.reshape((3, n, 3)), odom_flat.reshape((4, n, 3))
    if due & SONAR:
        _sonar(state, sonar_draws, fb[13], fb[14], fb[15], distance)
    if due & ODOMETRY:
        _odometry(state, odom_draws, fb[9:13], pos, q_odom, velocity, rates_odom)
    _imu(state, accel, fb[16], fb[0:3], fb[3:6], imu_draws, fb[6:9], q, rates, force, f_world)
    for b in range(n):
        s = slots[b]
        _put_stamp(i4, s[IMU_STAMP], sec, nanosec)
        _put(f8, s, IMU_Q, q[b], 4)
        _put(f8, s, IMU_RATES, rates[b], 3)
        _put(f8, s, IMU_FORCE, force[b], 3)
        if due & SONAR:
            _put_stamp(i4, s[SONAR_STAMP], sec, nanosec)
            if s[RANGE] >= 0:
                f4[s[RANGE]] = np.float32(distance[b])
        if due & ODOMETRY:
            _put_stamp(i4, s[ODOM_STAMP], sec, nanosec)
            _put(f8, s, ODOM_POSITION, pos[b], 3)
            _put(f8, s, ODOM_Q, q_odom[b], 4)
            _put(f8, s, ODOM_VELOCITY, velocity[b], 3)
            _put(f8, s, ODOM_RATES, rates_odom[b], 3)
            _put_stamp(i4, s[TF_STAMP], sec, nanosec)
            _put(f8, s, TF_POSITION, pos[b], 3)
            _put(f8, s, TF_Q, q_odom[b], 4)
            _put_stamp(i4, s[MOTOR_STAMP], sec, nanosec)
            _put(f8, s, MOTOR_SPEEDS, state[b, 13:17], 4)


class StepArena:
    """The arrays :func:`_advance_and_sample` reads and writes, in one float buffer ``fb``: the sensors'
    constants, their noise draws (``sensors``' draw buffers become views of it, so :meth:`.Sensors._draws`
    fills them in place, in the order and with the numbers it always has), the readings, and ``state``,
    ``command`` and ``plant``'s coefficients, wrench, acceleration, frame and work space, their values copied
    in: :attr:`state`, :attr:`command` and :attr:`plant_arrays` (for :meth:`.Plant.adopt`) are the views
    their owner then keeps."""

    def __init__(self, sensors, plant, state: np.ndarray, command: np.ndarray):
        n = state.shape[0]
        self.sensors, self.n = sensors, n
        self.fb = fb = np.zeros(arena_size(n))
        c = sensors.config
        fb[0:3], fb[3:6], fb[6:9] = sensors._gyro_bias, sensors._accel_bias, sensors._imu_noise.std
        fb[9:13], fb[13:16], fb[16] = sensors._odom_noise.std, (c.sonar_noise, c.sonar_min_range,
                                                                c.sonar_max_range), sensors.gravity
        imu, odom, sonar = _draws(fb, n)
        sensors._imu_noise._buf, sensors._odom_noise._buf = imu.reshape(3, n, 3), odom.reshape(4, n, 3)
        sensors._sonar_noise._buf = sonar.reshape(1, n)
        fb[17:20], fb[20:24] = sensors._imu_noise.noisy, sensors._odom_noise.noisy
        fb[24] = sensors._sonar_noise.noisy[0]
        sensors.stream.adopt(fb[_block_at(n):])
        self.stream = sensors.stream
        per_step = {IMU: 3 * sensors._imu_noise.noisy_count, SONAR: sensors._sonar_noise.noisy_count,
                    ODOMETRY: 3 * sensors._odom_noise.noisy_count}
        #: how many draws the samples of each ``due`` take
        self.draws = [n * sum(count for bit, count in per_step.items() if due & bit) for due in range(8)]
        self.state, self.command, k, alpha, wrench, accel, frame, work = _plant(fb, n)
        self.state[:], self.command[:] = state, command
        self.plant_arrays = {"k": k, "alpha": alpha, "external_wrench": wrench, "accel": accel, "frame": frame,
                             "work": work}
        for name, source in (("k", plant.k), ("alpha", plant.alpha), ("external_wrench", plant.external_wrench),
                             ("accel", plant.accel), ("frame", plant._frame), ("work", plant._work)):
            self.plant_arrays[name][...] = source

    def take(self, due: int) -> int:
        """Where in the block the draws of the samples ``due`` start, the block refilled first when they would
        run past its end; the stream's place moves on past them (the kernel reads them)."""
        return self.stream.reserve(self.draws[due])


def blank_slots(n: int) -> np.ndarray:
    """Slots (n, SLOTS) that write nothing, to fill in."""
    return np.full((n, SLOTS), -1, dtype=np.int64)


class Readings:
    """A wire of plain arrays for a batch of ``n``: each reading of each vehicle at its own place, read back as
    the arrays :meth:`.SimRuntime.samples` gives (an offline flight's fused step). The stamps are not
    written (the caller knows the step)."""

    _SIZES = ((IMU_Q, 4), (IMU_RATES, 3), (IMU_FORCE, 3), (ODOM_POSITION, 3), (ODOM_Q, 4), (ODOM_VELOCITY, 3),
              (ODOM_RATES, 3), (MOTOR_SPEEDS, 4))

    def __init__(self, n: int):
        words = sum(size for _, size in self._SIZES) * n
        self.wire = np.zeros(8 * words + 8 * n, np.uint8)      # then the ranges, float32, a word each
        f8, f4 = self.wire.view(np.float64), self.wire.view(np.float32)
        self.slots, self.arrays, at = blank_slots(n), {}, 0
        for column, size in self._SIZES:
            self.arrays[column] = f8[at:at + size * n].reshape(n, size)
            self.slots[:, column:column + size] = at + np.arange(size * n).reshape(n, size)
            at += size * n
        self.slots[:, RANGE] = 2 * at + 2 * np.arange(n)
        self._ranges = f4[2 * at:2 * at + 2 * n:2]

    def samples(self, due: int, t_ns: int) -> list:
        """The samples ``due`` (fused bits) at ``t_ns`` as :meth:`.SimRuntime.samples` gives them, in its order
        (sonar, odometry and motor speeds, IMU); their arrays are this wire's, good until the next sampling."""
        a, out = self.arrays, []
        if due & SONAR:         # as sensor_msgs/Range carries it (float32), in float64 as samples() gives it
            out.append(Sample("sonar", t_ns, self._ranges.astype(np.float64)))
        if due & ODOMETRY:
            out.append(Sample("odom", t_ns, (a[ODOM_POSITION], a[ODOM_Q], a[ODOM_VELOCITY], a[ODOM_RATES])))
            out.append(Sample("motors", t_ns, a[MOTOR_SPEEDS]))
        out.append(Sample("imu", t_ns, (a[IMU_Q], a[IMU_RATES], a[IMU_FORCE])))
        return out
