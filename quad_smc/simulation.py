"""Closed-loop flight in one process: plant, sensors, estimator, controller.

The loop runs at the same rates as the ROS graph (physics 1 kHz, IMU and
control 500 Hz, sonar 50 Hz) with a zero-order hold on the command, so an
offline run and a ROS run of the same scenario agree. It is batch-first: one
call flies N vehicles, each with its own rotor truth.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from quad_sim.config import validate
from quad_sim.dynamics import POS, QUAT, Plant
from quad_sim.faults import FaultSchedule
from quad_sim.rotation import quat_to_euler, wrap_angle
from quad_sim.sensors import SensorConfig, Sensors
from quad_sim.vehicle import RotorSet, Vehicle

from .controller import FlightController
from .geofence import Geofence
from .metrics import FlightMetrics
from .safety import SAFETY_SCHEMA, Supervisor
from .tracker import PositionTracker, return_tracker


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
    seed: int = 0
    physics_rate: float = 1000.0
    setpoint: tuple = (0.0, 0.0, 0.0, 1.0)  # roll, pitch, yaw [rad], altitude [m]
    initial_euler: tuple = (0.0, 0.0, 0.0)
    initial_altitude: float = 0.0           # 0 = standing on the ground
    steady_from: float = 5.0
    tracker: dict | None = None             # position-tracker parameters: every vehicle flies the mission
    faults: tuple = ()                      # plant faults (rotor_loss, dead_rotor, gust), docs/safety.md
    fence: dict | None = None               # geofence limits (quad_smc.geofence); with a tracker: a breach
                                            # starts the controller's failsafe, as in the nodes

    def with_(self, **changes) -> "Scenario":
        return replace(self, **changes)


@dataclass
class Trace:
    """Time series at the control rate of vehicle 0 (or all, for small batches)."""

    t: np.ndarray
    euler: np.ndarray          # (steps, N, 3) true roll, pitch, yaw [rad]
    altitude: np.ndarray       # (steps, N)
    measured_euler: np.ndarray  # (steps, N, 3) what the controller used
    command: np.ndarray        # (steps, N, 4)
    integral: np.ndarray | None  # (steps, N, 4) offset-cancellation term, when the law has one
    position: np.ndarray       # (steps, N, 3) true position [m]
    reference: np.ndarray      # (steps, N, 4) setpoint roll, pitch, yaw [rad], altitude [m]


@dataclass
class Outcome:
    results: list[dict]
    trace: Trace | None
    controller: FlightController
    tracker: PositionTracker | None = None
    supervisors: list | None = None         # per vehicle, when the scenario has a fence


def run(scn: Scenario, record: bool = False) -> Outcome:
    v, n = scn.vehicle, scn.batch
    rng = np.random.default_rng(scn.seed)
    plant = Plant(v, scn.truth or v.nominal, batch=n, dt=1.0 / scn.physics_rate,
                  k=scn.truth_k, alpha=scn.truth_alpha)
    sensors = Sensors(scn.sensors, v.gravity, rng)
    ctrl = FlightController(v, scn.gains, scn.law, batch=n, rate=scn.sensors.imu_rate, model=scn.model)
    est = ctrl.new_estimator(scn.gains, scn.sensors.imu_rate, scn.sensors.sonar_min_range)
    faults = FaultSchedule(scn.faults)
    if any(f.args.get("sensor") for f in faults.faults):
        raise ValueError("offline runs take plant faults only; sensor faults need the simulator node")
    base_k, base_alpha = plant.k.copy(), plant.alpha.copy()
    x = plant.initial_state(position=(0.0, 0.0, scn.initial_altitude), euler=scn.initial_euler)
    est.altitude[:] = scn.initial_altitude
    ref = np.broadcast_to(np.asarray(scn.setpoint, float), (n, 4)).copy()
    step = scn.setpoint[3] - scn.initial_altitude
    metrics = FlightMetrics(n, scn.steady_from, settle_band=max(0.05 * abs(step), 0.02))

    imu_every = int(round(scn.physics_rate / scn.sensors.imu_rate))
    sonar_every = int(round(scn.physics_rate / scn.sensors.sonar_rate))
    odom_every = int(round(scn.physics_rate / scn.sensors.odom_rate))
    tracker = None
    if scn.tracker is not None:
        tracker = PositionTracker(scn.tracker, x[:, POS], v.gravity)
    fence = _FenceWatch(scn, n) if scn.fence is not None and tracker is not None else None
    steps = int(round(scn.duration * scn.physics_rate))
    cmd = np.zeros((n, 4))
    rows = []
    for i in range(steps):
        if i % imu_every == 0:
            t = i / scn.physics_rate
            if faults.faults:
                scale = faults.rotor_effectiveness(t)
                plant.k[:], plant.alpha[:] = base_k * scale, base_alpha * scale
                plant.external_wrench[:] = faults.wrench(t)
            if i % sonar_every == 0:
                est.sonar_update(t, sensors.sonar(x), 1.0 / scn.sensors.sonar_rate)
            if tracker is not None and i % odom_every == 0:
                pos, q, v_body, _ = sensors.odometry(x)
                ref[:] = tracker.update(t, pos, q, v_body)
                if fence is not None:
                    fence.odometry(t, pos, q, v_body, est.altitude, ref)
            est.imu_update(*sensors.imu(x, plant.accel))
            cmd = ctrl.update(t, est, ref if fence is None else fence.reference(t, ref, est.euler))
            if fence is not None:
                fence.after_command(est.altitude, cmd)
            true_euler = quat_to_euler(x[:, QUAT])
            error = ref - np.column_stack([true_euler, x[:, POS][:, 2]])
            error[:, 2] = wrap_angle(error[:, 2])
            metrics.update(t, error, cmd)
            if record:
                integ = ctrl.integral
                rows.append((t, true_euler, x[:, 2].copy(), est.euler.copy(), cmd.copy(),
                             None if integ is None else integ.copy(), x[:, POS].copy(), ref.copy()))
        x = plant.step(x, cmd, out=x)
    trace = None
    if record:
        t, e, z, me, c, integ, pos, refs = zip(*rows)
        trace = Trace(np.array(t), np.array(e), np.array(z), np.array(me), np.array(c),
                      None if integ[0] is None else np.array(integ), np.array(pos), np.array(refs))
    return Outcome(metrics.results(), trace, ctrl, tracker, fence.supervisors if fence else None)


class _FenceWatch:
    """The controller's failsafe on a geofence breach, offline: one :class:`Supervisor` per vehicle
    (the node's), fed the same odometry; a vehicle that left the fence flies back inside on a tracker
    of its own (as the tracker node does in failsafe) and lands there."""

    def __init__(self, scn: Scenario, n: int):
        self.fence = Geofence(scn.fence)
        self.tracker_params = scn.tracker
        self.gravity = scn.vehicle.gravity
        safety = validate(SAFETY_SCHEMA, {})
        self.supervisors = [Supervisor(safety) for _ in range(n)]
        for s in self.supervisors:
            s.arm()
        self.returns: dict[int, PositionTracker] = {}
        self._ref = np.zeros((n, 4))

    def odometry(self, t, pos, q, v_body, altitude, ref) -> None:
        for n, sup in enumerate(self.supervisors):
            if sup.check_fence(t, float(altitude[n]), self.fence.breach(pos[n])):
                self.returns[n] = return_tracker(self.tracker_params, self.fence, pos[n], self.gravity)
            if n in self.returns:
                ref[n] = self.returns[n].update(t, pos[n:n + 1], q[n:n + 1], v_body[n:n + 1])[0]

    def reference(self, t, ref, euler) -> np.ndarray:
        out = self._ref
        out[:] = ref
        for n, sup in enumerate(self.supervisors):
            if sup.mode == "failsafe":
                out[n] = sup.reference(t, ref[n:n + 1], float(euler[n, 2]))[0]
        return out

    def after_command(self, altitude, cmd) -> None:
        for n, sup in enumerate(self.supervisors):
            sup.landed(float(altitude[n]), False)
            if sup.mode not in ("armed", "failsafe"):
                cmd[n] = 0.0
