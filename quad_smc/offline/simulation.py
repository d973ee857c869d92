"""Closed-loop flight in one process: plant, sensors, estimator, controller.

The loop runs the runtimes the nodes wrap (``quad_sim.runtime``,
``quad_smc.control.runtime``, ``quad_smc.mission.runtime``) at the rates of the
ROS graph (physics 1 kHz, IMU and control 500 Hz, sonar 50 Hz, odometry
100 Hz) with a zero-order hold on the command, so an offline run and a ROS
run of the same scenario agree, faults and failsafes included. It is
batch-first: one call flies N vehicles, each with its own rotor truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from quad_sim.config import ConfigError, validate
from quad_sim.dynamics import POS, QUAT, ROTOR
from quad_sim.faults import FaultSchedule
from quad_sim.fused import Readings
from quad_sim.rotation import quat_to_euler, wrap_angle
from quad_sim.runtime import SimRuntime
from quad_sim.sensors import SensorConfig
from quad_sim.vehicle import RotorSet, Vehicle

from ..control.controller import FlightController
from ..control.runtime import TRACE_WIDTH, WATCH_PERIOD_S, ControllerRuntime, seen_at, trace_columns
from ..control.safety import SAFETY_SCHEMA, rate_refusal
from ..mission.geofence import FENCE_SCHEMA, Geofence
from ..mission.runtime import TrackerRuntime
from ..mission.tracker import PositionTracker
from ..stack.parameters import SIMULATOR_SCHEMA
from .metrics import FlightMetrics


@dataclass
class Scenario:
    vehicle: Vehicle
    gains: dict
    law: str
    truth: RotorSet | None = None           # the plant's rotors (default: the nominal ones)
    truth_k: np.ndarray | None = None       # (N, 4) per-vehicle truth, overrides ``truth``
    truth_alpha: np.ndarray | None = None
    model: RotorSet | None = None           # the controller's rotor model (default: nominal)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    batch: int = 1
    duration: float = 30.0
    seed: int | tuple = 0                   # the noise stream's seed (a fleet's vehicle: its own entropy tuple)
    physics_rate: float = 1000.0
    control_rate: float | None = None       # the controller's imu_rate parameter (default: the IMU's rate);
                                            # one the IMU's stamps disagree with is refused, as arming is
    setpoint: tuple = (0.0, 0.0, 0.0, 1.0)  # roll, pitch, yaw [rad], altitude [m]
    initial_euler: tuple = (0.0, 0.0, 0.0)
    initial_altitude: float = 0.0           # 0 = standing on the ground
    start_xy: tuple = (0.0, 0.0)            # where it stands in odom [m] (a fleet's vehicles stand apart)
    steady_from: float = 5.0
    tracker: dict | None = None             # position-tracker parameters: every vehicle flies the mission
    end_with_mission: bool = False          # with a tracker: the run ends once every vehicle's mission is
                                            # done (its last hold), as `fly` ends a flight
    faults: tuple = ()                      # fault lines as the simulator node takes them (docs/safety.md):
                                            # plant faults, and sensor faults (which imply supervision)
    fence: dict | None = None               # geofence limits (quad_smc.mission.geofence); with a tracker: a breach
                                            # starts the controller's failsafe, as in the nodes
    safety: dict | None = None              # the controller's safety parameters (quad_smc.control.safety): the run
                                            # is then supervised as the node is (gating, tilt stop, failsafe);
                                            # implied by a sensor fault or a fence. None otherwise: the law
                                            # alone, as the paper's studies fly it
    land_at: float | None = None            # simulated s: every armed vehicle lands after the first IMU sample
                                            # stamped at or after it, as the controller node's land_at has it
                                            # (`fly` lands so at a flight's end); implies supervision
    arm_at: float | None = None             # simulated s: armed after the first IMU sample stamped at or after
                                            # it, through the pre-arm checks (the node's arm_at, `fly --arm-at`);
                                            # implies supervision. None: the law flies from t = 0

    def with_(self, **changes) -> "Scenario":
        return replace(self, **changes)


@dataclass
class Trace:
    """Every control step (IMU period) of every vehicle of the batch: what a run looked like (``record=True``).

    ``quad_smc.offline.timeseries`` writes it as a table; the metrics are means of the same samples.
    """

    t: np.ndarray
    euler: np.ndarray          # (steps, N, 3) true roll, pitch, yaw [rad]
    altitude: np.ndarray       # (steps, N)
    measured_euler: np.ndarray  # (steps, N, 3) what the controller used
    command: np.ndarray        # (steps, N, 4)
    integral: np.ndarray | None  # (steps, N, 4) offset-cancellation term, when the law has one
    position: np.ndarray       # (steps, N, 3) true position [m]
    reference: np.ndarray      # (steps, N, 4) setpoint roll, pitch, yaw [rad], altitude [m]
    rotor_speed: np.ndarray    # (steps, N, 4) the rotors' actual speeds [rad/s] (after the motor lag)
    measured_altitude: np.ndarray  # (steps, N) the controller's altitude estimate [m]
    saturated: np.ndarray      # (steps, N) the mixer clipped a rotor speed in that step

    def error(self) -> np.ndarray:
        """(steps, N, 4) reference - true roll, pitch, yaw [rad] (yaw wrapped), altitude [m]: what the
        summaries average."""
        e = self.reference - np.concatenate([self.euler, self.altitude[..., None]], axis=2)
        e[..., 2] = wrap_angle(e[..., 2])
        return e


def trace_of(plant: dict, control: dict, end_ns: int | None = None) -> Trace:
    """A run's :class:`Trace` from what the simulator recorded each step (``SimRuntime.trace_arrays``) and
    the controller each IMU sample it took (``ControllerRuntime.trace_arrays``), the steps before ``end_ns``.

    The same code joins them offline and for `fly --timeseries` (the two nodes' files), so one flight gives
    one table. A step carries the controller's state after the IMU sample given in it; a step without one
    (a dropout) holds the last, as the rotors hold its command.
    """
    keep = slice(None) if end_ns is None else plant["t_ns"] < end_ns
    t_ns, imu_ns, state, command = (plant[k][keep] for k in ("t_ns", "imu_ns", "state", "command"))
    taken = {int(s): i for i, s in enumerate(control["stamp_ns"])}
    rows, last = np.empty(t_ns.size, dtype=np.int64), -1
    for k, stamp in enumerate(imu_ns.tolist()):
        last = rows[k] = taken.get(stamp, last)
    n = state.shape[1]
    values = np.concatenate([control["control"], np.full((1, n, TRACE_WIDTH), np.nan)])[rows]   # -1: none yet
    field = {name: values[..., columns] for name, columns in trace_columns().items()}
    integral = field["integral"]
    return Trace(t=t_ns / 1e9, euler=quat_to_euler(state[..., QUAT]), altitude=state[..., 2].copy(),
                 measured_euler=field["measured_euler"], command=command,
                 integral=None if np.isnan(integral).all() else integral, position=state[..., POS].copy(),
                 reference=field["reference"], rotor_speed=state[..., ROTOR].copy(),
                 measured_altitude=field["measured_altitude"][..., 0], saturated=field["saturated"][..., 0] > 0.5)


@dataclass
class Outcome:
    results: list[dict]
    trace: Trace | None
    controller: FlightController
    tracker: PositionTracker | None = None
    supervisors: list | None = None         # per vehicle, when the run was supervised
    runtime: ControllerRuntime | None = None
    flown_s: float = 0.0                    # simulated time flown (less than the duration: a mission's end)
    touchdown_altitude: np.ndarray | None = None  # per vehicle, supervised: the true altitude when a landing first
                                                  # (or a failsafe's descent) stopped the motors; NaN if none did


CLOCK_RATE_HZ = next(p.default for p in SIMULATOR_SCHEMA if p.name == "clock_rate")


def supervised(scn: Scenario) -> bool:
    """A run with the controller node's safety logic: asked for, or needed by a sensor fault or a fence."""
    return (scn.safety is not None or scn.fence is not None or scn.land_at is not None or scn.arm_at is not None
            or any(f.args.get("sensor") for f in FaultSchedule(scn.faults).faults))


def safety_params(scn: Scenario) -> dict:
    """The node's safety defaults, then the scenario's; a noiseless IMU repeats itself, so no stuck test."""
    values = validate(SAFETY_SCHEMA, {})
    if scn.sensors.gyro_noise_deg_s == 0 and scn.sensors.accel_noise == 0:
        values["imu_stuck_samples"] = 0
    return {**values, **(scn.safety or {})}


def sim_of(scn: Scenario, command_timeout: float = math.inf) -> SimRuntime:
    """The scenario's simulated plant and sensors (``command_timeout``: the simulator node's watchdog; offline
    every step is answered). A run without a position loop draws no odometry, so that it keeps its noise
    stream."""
    v = scn.vehicle
    return SimRuntime(v, scn.truth or v.nominal, scn.sensors, np.random.default_rng(scn.seed), scn.physics_rate,
                      batch=scn.batch, truth_k=scn.truth_k, truth_alpha=scn.truth_alpha, faults=scn.faults,
                      command_timeout=command_timeout, initial_position=(*scn.start_xy, scn.initial_altitude),
                      initial_euler=scn.initial_euler, odometry=scn.tracker is not None
                      or scn.gains.get("altitude_source", "sonar") != "sonar")


class Flight:
    """One scenario's closed loop, stepped one IMU period at a time: :func:`run` steps it to its end, a fleet
    (``quad_smc.offline.fleet``) steps one per vehicle side by side."""

    def __init__(self, scn: Scenario, record: bool = False):
        v, n = scn.vehicle, scn.batch
        rate = scn.control_rate or scn.sensors.imu_rate
        refusal = rate_refusal(scn.sensors.imu_rate, rate)
        if refusal:                # what the controller node answers an arm request with, before the flight
            raise ConfigError(f"arming refused: {refusal}")
        self.scn, self.record, self.watched = scn, record, supervised(scn)
        self.sim = sim = sim_of(scn)
        self.params = params = {**scn.gains, **safety_params(scn)} if self.watched else scn.gains
        self.ctl = ctl = ControllerRuntime(v, params, rate, batch=n, model=scn.model, law=scn.law,
                                           supervised=self.watched, sonar_min_range=scn.sensors.sonar_min_range)
        ctl.estimator.altitude[:] = scn.initial_altitude
        if self.watched:
            ctl.schedule(arm_at=scn.arm_at, land_at=scn.land_at)
            if scn.arm_at is None:
                ctl.arm(0.0)
        ref = np.broadcast_to(np.asarray(scn.setpoint, float), (n, 4)).copy()
        ctl.set_reference(ref, standing=True)
        step = scn.setpoint[3] - scn.initial_altitude
        self.metrics = FlightMetrics(n, scn.steady_from, settle_band=max(0.05 * abs(step), 0.02))
        self.trk = trk = None
        if scn.tracker is not None:
            self.trk = trk = TrackerRuntime({**validate(FENCE_SCHEMA, {}), **scn.tracker, **(scn.fence or {})},
                                            v.gravity, n)
            if scn.fence is None:
                trk.fence = Geofence({**trk.p, "fence.enabled": False, "min_altitude": -1e9, "max_altitude": 1e9})
            if scn.arm_at is None:
                trk.start(sim.state[:, POS])
            # Armed at a stated tick: until then it holds the vehicle at its odometry, as the node does.
            trk.modes = [s.mode for s in ctl.supervisors]
        self.watch_every = int(round(WATCH_PERIOD_S * 1e9 / sim.dt_ns))
        # When the controller node counts a sample as seen: its clock is the last /clock, sent after the answer
        # of the step it stamps (the simulator's default clock_rate), and a newer stamp is taken instead (seen_at).
        self.clock_every = int(round(scn.physics_rate / CLOCK_RATE_HZ))
        self.timeout = params.get("sensor_timeout")
        self.steps = int(round(scn.duration * scn.physics_rate))
        self.touchdown, self.touchdowns = np.full(n, np.nan), 0
        self.ended = False
        if record:
            sim.trace, ctl.trace = [], []
        # The fused step (quad_sim.fused, as the simulator node takes it): the plant's step and the next
        # samples in one call, into these arrays; ``_due`` what the last one sampled (0: samples() instead).
        self.readings, self._due = Readings(n), 0

    @property
    def done(self) -> bool:
        """The duration flown, or (``end_with_mission``) every vehicle's mission."""
        return self.ended or self.sim.step >= self.steps

    def step(self, integrate: bool = True) -> None:
        """One IMU period: the samples due to the controller and the tracker, the command, the plant
        (``integrate`` False: the command set, the plant left to a fleet's batch, ``FleetRuntime``)."""
        sim, ctl, trk, scn, watched = self.sim, self.ctl, self.trk, self.scn, self.watched
        t_ns = sim.t_ns
        t = sim.step / scn.physics_rate
        x = sim.state
        clock_every = self.clock_every
        clock_ns = (sim.step - 1) // clock_every * clock_every * sim.dt_ns if sim.step else 0
        due, self._due = self._due or sim.sample_into(self.readings.wire, self.readings.slots), 0
        for sample in self.readings.samples(due, t_ns) if due else sim.samples():
            seen = t_ns if self.timeout is None else seen_at(clock_ns, sample.stamp_ns, self.timeout, True)
            if sample.sensor == "sonar":
                ctl.sonar(sample.stamp_ns, seen, sample.values)
            elif sample.sensor == "odom":
                pos, q, v_body, _ = sample.values
                ctl.odometry(sample.stamp_ns, seen, pos[:, 2])       # the altitude's source, if it is one
                if trk is None:
                    continue
                # As in the graph: the tracker answers every sample (a refused one: the setpoint held), its
                # pose goes to the controller as the setpoint message carries it, and the geofence verdict
                # counts after the IMU sample last answered.
                trk.odometry(sample.stamp_ns / 1e9, pos, q, v_body)
                ctl.setpoint(sample.stamp_ns / 1e9, seen, trk.position[:, 2], trk.orientation)
                if scn.fence is not None and ctl.fence(ctl.last_sample_t, trk.breaches):
                    _follow_modes(trk, ctl)
            elif sample.sensor == "imu":
                ctl.imu(sample.stamp_ns / 1e9, seen, *sample.values)
                if trk is not None and watched:
                    _follow_modes(trk, ctl)
        if watched and sim.step % self.watch_every == 0 and ctl.watch(t_ns) and trk is not None:
            _follow_modes(trk, ctl)
        if watched and ctl.touchdowns != self.touchdowns:       # stopped in this step: where it was
            self.touchdowns = ctl.touchdowns
            down = np.isnan(self.touchdown) & ~np.isnan(ctl.landed_at)
            self.touchdown[down] = x[down, 2]
        cmd = ctl.command
        self.metrics.update_from_state(t, x, ctl.reference, cmd, ctl.ctrl.saturated)
        sim.set_command(cmd)
        if integrate:
            self._due = sim.advance_into(self.readings.wire, self.readings.slots)[1]
        if scn.end_with_mission and trk is not None and trk.tracker is not None and trk.tracker.done.all():
            self.ended = True

    def outcome(self) -> Outcome:
        sim, ctl, trk = self.sim, self.ctl, self.trk
        trace = trace_of(sim.trace_arrays(), ctl.trace_arrays()) if self.record else None
        return Outcome(self.metrics.results(), trace, ctl.ctrl, trk.tracker if trk else None,
                       ctl.supervisors if self.watched else None, ctl, sim.step / self.scn.physics_rate,
                       self.touchdown if self.watched else None)


def run(scn: Scenario, record: bool = False) -> Outcome:
    """Fly ``scn`` to its end (``record``: with its :class:`Trace`)."""
    flight = Flight(scn, record)
    while not flight.done:
        flight.step()
    return flight.outcome()


def _follow_modes(trk: TrackerRuntime, ctl: ControllerRuntime) -> None:
    """The controller's modes to the tracker, as the mode topic carries them in the graph."""
    for n, sup in enumerate(ctl.supervisors):
        trk.controller_mode(sup.mode, n)
