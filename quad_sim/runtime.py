"""The simulated vehicle between two IMU samples, with no ROS in it.

:class:`SimRuntime` owns the plant, the sensor models, the fault schedule and
the rate schedule of the samples (IMU, sonar, odometry, motor telemetry). The
``simulator`` node and the offline simulation (``quad_smc.offline.simulation``) both
step it::

    for sample in sim.samples():   # what falls due now, through the active faults
        ...                        # publish it, or hand it to the controller
    sim.set_command(speeds)        # rotor speeds [rad/s], (N, 4)
    sim.advance()                  # integrate one IMU period (RK4 at physics_rate)

It is batch-first: N vehicles, each with its own rotor truth, one fault
schedule for all of them. A fleet of vehicles of several kinds, each with its own noise and faults, is a
:class:`FleetRuntime` over one SimRuntime per vehicle: their plants step as one batch.
"""
from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np

from .config import ConfigError, Param
from .dynamics import ROTOR, Plant
from .faults import FaultSchedule
from .fused import IMU, ODOMETRY, SONAR, StepArena, _advance_and_sample, _sample_into, blank_slots
from .samples import Sample
from .sensors import SENSOR_SCHEMA, SensorConfig, Sensors
from .test_stand import STAND_SCHEMA
from .vehicle import ROTOR_NAMES, RotorSet, Vehicle

PLANT_SCHEMA = (
    Param("vehicle", "str", "large", "vehicle file: shipped name (large, small, micro, heavy) or path"),
    Param("rotor_set", "str", "nonidentical", "the plant's rotor truth: a rotor set of the vehicle file"),
    Param("truth_file", "str", "", "identified-coefficients YAML to use as the truth instead of rotor_set"),
    Param("seed", "int", 0, "seed of the one random generator (same seed, same run)", low=0, high=2**31 - 1),
    Param("physics_rate", "float", 1000.0, "RK4 integration rate [Hz]", low=100.0, high=10000.0),
    Param("command_timeout", "float", 0.1, "no command for this long (sim time) stops the motors [s]",
          low=0.001, high=10.0),
    Param("initial_position", "float[]", [0.0, 0.0, 0.0], "start position in odom [m] (z = 0: on the ground)",
          low=-1e4, high=1e4, length=3),
    Param("initial_yaw_deg", "float", 0.0, "start heading [deg]", low=-180.0, high=180.0),
    Param("faults", "str[]", [], "fault schedule, one 'KIND start=S [duration=D] key=value' per entry "
          "(docs/safety.md); more at run time on faults/inject"),
) + tuple(replace(p, name="sensors." + p.name) for p in SENSOR_SCHEMA)
TEST_STAND_SCHEMA = tuple(replace(p, name="test_stand." + p.name) for p in STAND_SCHEMA)


def check_plant_params(v: dict, rates: tuple[str, ...] = ()) -> None:
    """What no single parameter's range says: fault lines parse, every rate divides the physics rate."""
    for i, line in enumerate(v.get("faults", ())):
        try:
            FaultSchedule([line])
        except ConfigError as exc:
            raise ConfigError(f"parameter 'faults' entry {i}: {exc}") from None
    rate = v["physics_rate"]
    for key in ("sensors.imu_rate", "sensors.sonar_rate", "sensors.odom_rate") + rates:
        ratio = rate / v[key]
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"parameter '{key}': {v[key]:g} Hz must divide physics_rate ({rate:g} Hz)")
    if v["sensors.sonar_min_range"] >= v["sensors.sonar_max_range"]:
        raise ConfigError("parameter 'sensors.sonar_min_range' must be below sensors.sonar_max_range")


def sensor_config(values: dict) -> SensorConfig:
    """The ``sensors.*`` entries of validated parameters as a :class:`SensorConfig`."""
    return SensorConfig.from_values({k[len("sensors."):]: v for k, v in values.items() if k.startswith("sensors.")})


# A step's samples in publication order, by sensor (SimRuntime.samples).
_ORDER = {"sonar": 0, "odom": 1, "motors": 1, "imu": 2}


def _blank(sensor: str, values, v: float):
    """The sample with its readings replaced by ``v`` (the NaN and Inf faults)."""
    if sensor == "sonar":
        return np.full_like(values, v)
    if sensor == "imu":
        q, rates, f = values
        return q, np.full_like(rates, v), np.full_like(f, v)
    pos, *rest = values
    return (np.full_like(pos, v), *rest)


class SimRuntime:
    def __init__(self, vehicle: Vehicle, truth: RotorSet, config: SensorConfig, rng: np.random.Generator,
                 physics_rate: float = 1000.0, batch: int = 1, truth_k: np.ndarray | None = None,
                 truth_alpha: np.ndarray | None = None, faults=(), command_timeout: float = math.inf,
                 initial_position=(0.0, 0.0, 0.0), initial_euler=(0.0, 0.0, 0.0), odometry: bool = True):
        """``odometry`` False: draw no odometry (a run without a position loop keeps its noise stream)."""
        self.vehicle, self.config, self.batch = vehicle, config, batch
        self.plant = Plant(vehicle, truth, batch=batch, dt=1.0 / physics_rate, k=truth_k, alpha=truth_alpha)
        self.sensors = Sensors(config, vehicle.gravity, rng)
        self.faults = FaultSchedule(faults)
        self._base_k, self._base_alpha = self.plant.k.copy(), self.plant.alpha.copy()
        self.state = self.plant.initial_state(position=initial_position, euler=initial_euler)
        self.imu_every = int(round(physics_rate / config.imu_rate))
        self.sonar_every = int(round(physics_rate / config.sonar_rate))
        self.odom_every = int(round(physics_rate / config.odom_rate))
        self.dt_ns = int(round(1e9 / physics_rate))
        self.odometry, self.command_timeout = odometry, command_timeout
        self.step = 0
        self.command = np.zeros((batch, 4))
        self.last_command_ns = -10**18
        self.watchdog_tripped = False
        self._stuck: dict[str, object] = {}
        self._delayed: list[tuple[int, Sample]] = []      # (due ns, sample), in the order they were taken
        # [] to record every step (trace_arrays); the stamp of the IMU sample samples() gave in this step, or -1
        self.trace: list | None = None
        self._imu_given_ns = -1
        # The state, the command, the plant's arrays and the draws in one buffer for the fused step (fused.py);
        # None (a fleet's vehicle, whose state is a row of the fleet's): samples() and advance() only.
        self._arena: StepArena | None = StepArena(self.sensors, self.plant, self.state, self.command)
        # What falls due at each step of the schedule's period (fused.IMU, SONAR, ODOMETRY bits), by step % period.
        self._period = math.lcm(self.imu_every, self.sonar_every, self.odom_every)
        self._dues = {s: IMU | (SONAR if s % self.sonar_every == 0 else 0)
                      | (ODOMETRY if odometry and s % self.odom_every == 0 else 0)
                      for s in range(0, self._period, self.imu_every)}
        self.state, self.command = self._arena.state, self._arena.command
        self.plant.adopt(**self._arena.plant_arrays)

    def warm_up(self) -> None:
        """Compile the plant's and the sensors' kernels now, on throw-away copies (the run's state and noise
        stream are untouched): a node then does no compiling once it has said it is up."""
        sensors = Sensors(self.config, self.vehicle.gravity, np.random.default_rng(0))
        x = self.state.copy()
        arena, wire, slots = StepArena(sensors, self.plant, x, self.command), np.zeros(8, np.uint8), \
            blank_slots(self.batch)
        sensors.imu(x, self.plant.accel)
        sensors.odometry(x)
        sensors.sonar(x)
        copy.deepcopy(self.plant).step(x, np.zeros_like(self.command), out=x)
        every = IMU | SONAR | ODOMETRY
        _sample_into(arena.fb, wire, slots, self.batch, 0, every, arena.take(every))
        _advance_and_sample(arena.fb, wire, slots, self.batch, self.plant.dt, self.imu_every, 0, IMU, arena.take(IMU))

    @property
    def t_ns(self) -> int:
        return self.step * self.dt_ns

    def add_fault(self, text: str):
        return self.faults.add(text)

    def clear_faults(self) -> None:
        self.faults.faults.clear()
        self._apply_plant_faults(self.t_ns / 1e9)          # the plant's own rotors again

    def _apply_plant_faults(self, t: float) -> None:
        scale = self.faults.rotor_effectiveness(t)
        self.plant.k[:], self.plant.alpha[:] = self._base_k * scale, self._base_alpha * scale
        self.plant.external_wrench[:] = self.faults.wrench(t)

    def samples(self) -> list[Sample]:
        """What falls due at the current step (an IMU step), through the active faults.

        In publication order: sonar, odometry and motor speeds, IMU, each sensor's delayed samples now due
        before its new one; a step's IMU sample comes after the inputs the controller takes before it. The
        noise is drawn in a fixed order (sonar, odometry, IMU), so one seed gives one run.
        """
        t_ns, x, faulty = self.t_ns, self.state, bool(self.faults.faults)
        t = t_ns / 1e9
        out = []
        if faulty:
            self._apply_plant_faults(t)
        if self._delayed:
            out += [s for due, s in self._delayed if due <= t_ns]
            self._delayed = [d for d in self._delayed if d[0] > t_ns]
        if self.step % self.sonar_every == 0:
            distance = self.sensors.sonar(x)
            burst = self._noise_scale("sonar", t) if faulty else 1.0
            if burst != 1.0:
                distance = distance + (burst - 1.0) * self.config.sonar_noise * self.sensors.normal(self.batch)
            # As sensor_msgs/Range carries it (float32): offline and over ROS the controller reads one value.
            self._add(out, "sonar", t_ns, distance.astype(np.float32).astype(np.float64))
        if self.odometry and self.step % self.odom_every == 0:
            self._add(out, "odom", t_ns, self.sensors.odometry(x))
            out.append(Sample("motors", t_ns, x[:, ROTOR].copy()))
        q, rates, f = self.sensors.imu(x, self.plant.accel)
        burst = self._noise_scale("imu", t) if faulty else 1.0
        if burst != 1.0:
            c, draw = self.config, self.sensors.normal
            rates = rates + (burst - 1.0) * np.radians(c.gyro_noise_deg_s) * draw(self.batch, (3,))
            f = f + (burst - 1.0) * c.accel_noise * draw(self.batch, (3,))
        self._add(out, "imu", t_ns, (q, rates, f))
        if len(out) > 1:
            out.sort(key=lambda s: _ORDER[s.sensor])    # stable: within a sensor, as taken
        if self.trace is not None:
            self._imu_given_ns = next((s.stamp_ns for s in reversed(out) if s.sensor == "imu"), -1)
        return out

    def sample_into(self, wire: np.ndarray, slots: np.ndarray, stamp_offset_ns: int = 0) -> int:
        """What :meth:`samples` gives at this step, written into ``wire`` (uint8, native-endian) at ``slots``
        (:mod:`.fused`), stamped ``stamp_offset_ns`` after the step's time, in one compiled call: the same
        readings from the same noise draws. Returns what fell due (fused.IMU, SONAR, ODOMETRY bits; the
        motor speeds come with the odometry), or 0 when this step needs :meth:`samples` instead (a fault
        scheduled, a delayed sample to give): then nothing was drawn or written."""
        if self._arena is None or self.faults.faults or self._delayed:
            return 0
        due, at = self._due_now()
        _sample_into(self._arena.fb, wire, slots, self.batch, stamp_offset_ns + self.t_ns, due, at)
        return due

    def advance_into(self, wire: np.ndarray, slots: np.ndarray, stamp_offset_ns: int = 0) -> tuple[bool, int]:
        """:meth:`advance`, then :meth:`sample_into` at the step it reaches: the plant's step, the sensors and
        the writing in one compiled call. Returns (advance's answer, sample_into's); with 0, nothing was
        sampled (the step reached needs :meth:`samples`)."""
        if self._arena is None or self.faults.faults or self._delayed:
            return self.advance(), 0
        stopped = self.hold_command()
        self.step = step = self.step + self.imu_every
        due, at = self._due_now()
        _advance_and_sample(self._arena.fb, wire, slots, self.batch, self.plant.dt, self.imu_every,
                            stamp_offset_ns + step * self.dt_ns, due, at)
        return stopped, due

    def _due_now(self) -> tuple[int, int]:
        """What falls due at this step (fused bits), and where its draws start in the arena's noise block."""
        due = self._dues[self.step % self._period]
        if self.trace is not None:
            self._imu_given_ns = self.t_ns
        return due, self._arena.take(due)

    def _noise_scale(self, sensor: str, t: float) -> float:
        bursts = [f.args["scale"] for f in self.faults.sensor(sensor, t) if f.kind == "noise_burst"]
        return max(bursts) if bursts else 1.0

    def _add(self, out: list, sensor: str, t_ns: int, values) -> None:
        """A reading through the faults on its sensor: dropped, stuck, blanked, delayed or as taken."""
        if not self.faults.faults:
            out.append(Sample(sensor, t_ns, values))
            return
        kinds = {f.kind: f for f in self.faults.sensor(sensor, t_ns / 1e9)}
        if "dropout" in kinds:
            return
        if "stuck" in kinds:
            values = self._stuck.setdefault(sensor, values)      # the reading at the start, restamped
        else:
            self._stuck.pop(sensor, None)
            if "nan" in kinds or "inf" in kinds:
                values = _blank(sensor, values, math.nan if "nan" in kinds else math.inf)
        if "delay" in kinds:
            self._delayed.append((t_ns + int(kinds["delay"].args["delay"] * 1e9), Sample(sensor, t_ns, values)))
            return
        out.append(Sample(sensor, t_ns, values))

    def set_command(self, speeds) -> None:
        """Rotor speeds (N, 4) [rad/s] from now on (zero-order hold); feeds the command watchdog."""
        self.command[:] = speeds
        self.last_command_ns = self.t_ns

    def command_written(self) -> None:
        """A node wrote a vehicle's command into :attr:`command` in place (a codec decoding into its row):
        the watchdog is fed as by :meth:`set_command`."""
        self.last_command_ns = self.t_ns

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """What :attr:`trace` recorded, one row per step: ``t_ns`` (S,), ``imu_ns`` (S,) the stamp of the IMU
        sample given in the step (-1: none), ``state`` (S, N, 17) before the step, ``command`` (S, N, 4) [rad/s]
        integrated over it (after the watchdog)."""
        rows = self.trace or []
        n = self.batch
        return {"t_ns": np.array([r[0] for r in rows], dtype=np.int64),
                "imu_ns": np.array([r[1] for r in rows], dtype=np.int64),
                "state": np.array([r[2] for r in rows]).reshape(len(rows), n, -1),
                "command": np.array([r[3] for r in rows]).reshape(len(rows), n, 4)}

    def advance(self) -> bool:
        """Integrate one IMU period; True when the command watchdog stopped the motors at this step
        (no command for ``command_timeout`` of simulated time: the motors stay off until one comes)."""
        stopped = self.hold_command()
        self.plant.step(self.state, self.command, out=self.state, steps=self.imu_every)
        self.step += self.imu_every
        return stopped

    def hold_command(self) -> bool:
        """The command the next IMU period integrates, through the watchdog (and into the trace): what
        :meth:`advance` does before the plant steps. True when the watchdog stopped the motors now."""
        stopped, t_ns = False, self.step * self.dt_ns
        if t_ns - self.last_command_ns > self.command_timeout * 1e9:
            self.command[:] = 0.0
            stopped = not self.watchdog_tripped and self.last_command_ns > 0
            self.watchdog_tripped = True
        else:
            self.watchdog_tripped = False
        if self.trace is not None:
            self.trace.append((t_ns, self._imu_given_ns, self.state.copy(), self.command.copy()))
            self._imu_given_ns = -1
        return stopped


class FleetRuntime:
    """Several vehicles' :class:`SimRuntime` (each its own vehicle, rotors, noise stream, faults and
    watchdog) whose plants step as one batch: one kernel call per IMU period for the whole fleet.

    Each runtime's state, rotor coefficients, external wrench and acceleration become its row of the
    fleet's plant (views), so its samples and faults work as alone; rows never mix, so each vehicle flies
    bit for bit as it would alone.
    """

    def __init__(self, sims: list[SimRuntime]):
        if len({(s.imu_every, s.dt_ns) for s in sims}) != 1:
            raise ConfigError("a fleet's vehicles share one physics rate and one IMU rate")
        self.sims = sims
        self.plant = Plant([s.vehicle for s in sims], dt=sims[0].plant.dt,
                           k=np.concatenate([s.plant.k for s in sims]),
                           alpha=np.concatenate([s.plant.alpha for s in sims]))
        self.state = np.concatenate([s.state for s in sims])
        self.command = np.zeros((len(sims), 4))
        for i, s in enumerate(sims):
            row = slice(i, i + 1)
            s.state, s._arena = self.state[row], None
            for name in ("k", "alpha", "external_wrench", "accel"):
                setattr(s.plant, name, getattr(self.plant, name)[row])

    @property
    def t_ns(self) -> int:
        return self.sims[0].t_ns

    @property
    def step(self) -> int:
        return self.sims[0].step

    @property
    def imu_every(self) -> int:
        return self.sims[0].imu_every

    @property
    def dt_ns(self) -> int:
        return self.sims[0].dt_ns

    def advance(self) -> list[bool]:
        """Integrate one IMU period of every vehicle; per vehicle, whether its watchdog stopped its motors."""
        stopped = [s.hold_command() for s in self.sims]
        for i, s in enumerate(self.sims):
            self.command[i] = s.command[0]
        self.plant.step(self.state, self.command, out=self.state, steps=self.sims[0].imu_every)
        for s in self.sims:
            s.step += s.imu_every
        return stopped


_ROTOR_NAMES = list(ROTOR_NAMES)


def parse_command(names: list[str], speeds: list[float], top: float) -> list[float] | None:
    """A rotor-speed command in rotor order, capped at ``top``, or None: four finite speeds >= 0, named
    rotor_1..4 (any order) or unnamed."""
    if len(speeds) != 4:
        return None
    if names and names != _ROTOR_NAMES:
        if len(names) != 4 or set(names) != set(ROTOR_NAMES):
            return None
        speeds = [speeds[names.index(n)] for n in ROTOR_NAMES]
    a, b, c, d = speeds
    if not (0.0 <= a < math.inf and 0.0 <= b < math.inf and 0.0 <= c < math.inf and 0.0 <= d < math.inf):
        return None                                         # NaN fails too
    return [min(a, top), min(b, top), min(c, top), min(d, top)]
