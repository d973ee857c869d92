"""`simulator`: the plant as a ROS 2 node. It owns /clock.

Each IMU period it publishes /clock and the sensor samples that fall due,
then integrates the physics (1 kHz RK4) over the period with the latest
rotor-speed command. With ``lockstep: true`` it first waits for the command
answering its latest IMU sample (matched by stamp), so a run is repeatable and
can go faster than real time; while no controller answers (start-up, a
controller killed, a timeout) it steps on the wall clock at
``real_time_factor``. A command watchdog stops the motors when no command has
arrived for ``command_timeout`` of simulated time.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import replace

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import String

from quad_sim.config import ConfigError, Param
from quad_sim.dynamics import ROTOR, Plant
from quad_sim.faults import FaultSchedule
from quad_sim.sensors import SENSOR_SCHEMA, SensorConfig, Sensors
from quad_sim.test_stand import STAND_SCHEMA, TestStand
from quad_sim.vehicle import load_vehicle

from ..identification import load_rotor_model
from ..metrics import LatencyHistogram
from .executor import LeanExecutor
from .wire import ImuWire, JointStateWire, OdometryWire, decode_joint_state
from .common import (CLOCK_QOS, CPU_WAKE_LATENCY, ROTOR_NAMES, SENSOR_QOS, THREAD_PRIORITY, RealTimeHold,
                     SchemaParameters, publish_status, run_node)

SCHEMA = (
    Param("mode", "str", "flight", "flight: the free vehicle; test_stand: held fixed, rotors swept one by one",
          choices=("flight", "test_stand")),
    Param("vehicle", "str", "large", "vehicle file: shipped name (large, small) or path"),
    Param("rotor_set", "str", "nonidentical", "the plant's rotor truth: a rotor set of the vehicle file"),
    Param("truth_file", "str", "", "identified-coefficients YAML to use as the truth instead of rotor_set"),
    Param("seed", "int", 0, "seed of the one random generator (same seed, same run)", low=0, high=2**31 - 1),
    Param("physics_rate", "float", 1000.0, "RK4 integration rate [Hz]", low=100.0, high=10000.0),
    Param("lockstep", "bool", True, "wait for the command answering each IMU sample before stepping on"),
    Param("lockstep_timeout", "float", 0.5, "wall time to wait for that command before stepping on [s]",
          low=0.001, high=60.0),
    Param("real_time_factor", "float", 1.0, "pace when not in lockstep (1 = real time)", low=0.01, high=100.0),
    Param("command_poll", "float", 0.002, "after each IMU sample, busy-take the command answering it for up to "
          "this long before sleeping on it (costs CPU while waiting, saves a wake-up); in real time only while the "
          "sample before was answered [s]", low=0.0, high=0.01),
    Param("real_time_spin", "float", 0.0003, "when not in lockstep, busy-wait this long before each IMU sample "
          "instead of sleeping to it: a sleeping (virtual) CPU wakes late [s]", low=0.0, high=0.002),
    Param("command_timeout", "float", 0.1, "no command for this long (sim time) stops the motors [s]",
          low=0.001, high=10.0),
    Param("initial_position", "float[]", [0.0, 0.0, 0.0], "start position in odom [m] (z = 0: on the ground)",
          low=-1e4, high=1e4, length=3),
    Param("initial_yaw_deg", "float", 0.0, "start heading [deg]", low=-180.0, high=180.0),
    Param("publish_clock", "bool", True, "publish /clock (the simulator is the only source)"),
    Param("clock_rate", "float", 100.0, "rate of /clock [Hz]: node clocks (timers) advance in these steps; "
          "message stamps stay exact (the controller dates its samples by them)", low=1.0, high=10000.0),
    Param("wait_for_subscribers", "str[]", [], "topics (of this node's publishers, e.g. imu/data, odom) that "
          "must have a subscriber before simulated time starts; empty: start at once"),
    CPU_WAKE_LATENCY,
    replace(THREAD_PRIORITY, description=THREAD_PRIORITY.description + "; real time only (in lockstep the "
            "simulator busy-waits on each answer and would starve ordinary processes)"),
    Param("faults", "str[]", [], "fault schedule, one 'KIND start=S [duration=D] key=value' per entry "
          "(docs/safety.md); more at run time on faults/inject"),
    Param("base_frame", "str", "base_link", "body frame id (REP-105)"),
    Param("odom_frame", "str", "odom", "world-fixed frame id (REP-105)"),
    Param("sonar_frame", "str", "sonar_link", "sonar frame id"),
) + tuple(replace(p, name="sensors." + p.name) for p in SENSOR_SCHEMA) + \
    tuple(replace(p, name="test_stand." + p.name) for p in STAND_SCHEMA)

STRUCTURAL = tuple(p.name for p in SCHEMA)   # changing any of them needs a restart

TOPICS = """topics (relative to the node's namespace, default /quad):
  publishes  imu/data            sensor_msgs/Imu        500 Hz  frame base_link
             sonar/range         sensor_msgs/Range       50 Hz  frame sonar_link (ULTRASOUND, REP-117)
             odom                nav_msgs/Odometry      100 Hz  odom -> base_link
             motor_speeds        sensor_msgs/JointState 100 Hz  measured rotor speeds [rad/s]
             /clock              rosgraph_msgs/Clock    100 Hz (clock_rate)
             /diagnostics        diagnostic_msgs/DiagnosticArray  1 Hz of simulated time
  subscribes command/motor_speed sensor_msgs/JointState         rotor_1..rotor_4 velocity [rad/s]
             faults/inject       std_msgs/String                one fault line (docs/safety.md) or 'clear'
mode test_stand (vehicle held fixed) publishes instead, per sample of the rotor under test:
             test_stand/rotor_speed sensor_msgs/JointState  name rotor_i, velocity [rad/s]
             test_stand/wrench   geometry_msgs/WrenchStamped frame rotor_i, force.z thrust [N], torque.z [N m]
             test_stand/power    sensor_msgs/BatteryState   frame rotor_i, voltage [V], current [A]"""


def stamp(ns: int, msg: Time | None = None) -> Time:
    msg = msg or Time()
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


def stamp_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


# In real time, the next sample is prepared (plant step, sensor models, encoding: ~0.1 ms) this long
# before it is due, so that at its time it only has to be sent.
PREPARE_LEAD_S = 0.0003


class Simulator(Node):
    def __init__(self):
        super().__init__("simulator")
        self.params = SchemaParameters(self, SCHEMA, read_only=STRUCTURAL, cross_check=self._check)
        p = self.params
        self.vehicle = load_vehicle(p["vehicle"])
        truth = load_rotor_model(p["truth_file"]) if p["truth_file"] else self.vehicle.rotor_set(p["rotor_set"])
        self.sensor_config = SensorConfig.from_values({k[len("sensors."):]: v for k, v in p.values.items()
                                                       if k.startswith("sensors.")})
        self.plant = Plant(self.vehicle, truth, dt=1.0 / p["physics_rate"])
        self.plant_rotors = truth
        self.faults = FaultSchedule(p["faults"])
        self._stuck: dict[str, object] = {}
        self._delayed: list[tuple[int, object, object]] = []     # (due ns, publisher, message)
        self.sensors = Sensors(self.sensor_config, self.vehicle.gravity, np.random.default_rng(p["seed"]))
        self.state = self.plant.initial_state(position=p["initial_position"],
                                              euler=(0.0, 0.0, np.radians(p["initial_yaw_deg"])))
        rate, c = p["physics_rate"], self.sensor_config
        self.imu_every = int(round(rate / c.imu_rate))
        self.sonar_every = int(round(rate / c.sonar_rate))
        self.odom_every = int(round(rate / c.odom_rate))
        self.clock_every = int(round(rate / p["clock_rate"]))
        self.dt_ns = int(round(1e9 / rate))
        self.step = 0
        self.command = np.zeros((1, 4))
        self.last_command_ns = -10**18
        self.last_command_stamp = -1
        self.rejected_commands = 0
        self.in_lockstep = False
        self.stats = {"imu_samples": 0, "answered": 0, "lockstep_timeouts": 0, "watchdog_stops": 0}
        # Wall time from each IMU sample to the arrival of the command answering it: from its stamp (the
        # time it was due: its publication in lockstep, its place on the wall clock in real time), and
        # from its publication. A sample with no answer within the histogram's limit counts as missing
        # (late), once the controller has answered at all.
        self.latency, self.latency_from_publish = LatencyHistogram(), LatencyHistogram()
        self._pending: dict[int, tuple[float, float]] = {}     # stamp -> (due, published), oldest first
        self._due_at: float | None = None           # wall time the next sample is due (real time only)
        self._watchdog_tripped = False
        self._build_messages()
        self.imu_pub = self.create_publisher(Imu, "imu/data", 10)
        self.sonar_pub = self.create_publisher(Range, "sonar/range", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self.motor_pub = self.create_publisher(JointState, "motor_speeds", 10)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if p["publish_clock"] else None
        # Without /clock the simulator stamps like a hardware driver: system time (ROS time).
        self.stamp_offset_ns = 0 if p["publish_clock"] else time.time_ns()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._wall_start = time.monotonic()
        self.command_sub = self.create_subscription(JointState, "command/motor_speed", self._on_command,
                                                    SENSOR_QOS, raw=True)
        self.create_subscription(String, "faults/inject", self._on_fault, 10)
        self._warm_up()
        lockstep = p["lockstep"] and p["mode"] == "flight"
        # In lockstep the simulator busy-waits on each answer: at a real-time priority that would starve
        # every ordinary process (the tracker, a monitor) on a small machine, and pacing needs none.
        self.real_time = RealTimeHold(self, p["cpu_wake_latency_us"], 0 if lockstep else p["thread_priority"])
        if lockstep and p["thread_priority"] > 0:
            self.get_logger().info(f"thread_priority {p['thread_priority']} not taken: in lockstep the simulator "
                                   f"busy-waits on each answer and stays at ordinary priority")
        pace = ("test stand, " if p["mode"] == "test_stand" else "") + (
            "lockstep" if lockstep else f"real time x{p['real_time_factor']:g}")
        self.get_logger().info(f"vehicle '{self.vehicle.name}' with rotor truth "
                               f"'{p['truth_file'] or p['rotor_set']}', {rate:g} Hz physics, {pace}")

    def destroy_node(self):
        self.real_time.close()
        super().destroy_node()

    def _warm_up(self) -> None:
        """Compile the sensor kernels now (a throw-away generator: the run's stream is untouched)."""
        sensors = Sensors(self.sensor_config, self.vehicle.gravity, np.random.default_rng(0))
        x = self.state.copy()
        sensors.imu(x, self.plant.accel)
        sensors.odometry(x)
        sensors.sonar(x)

    def _wait_for_subscribers(self, executor: LeanExecutor) -> None:
        publishers = {pub.topic_name: pub for pub in self.publishers}
        wanted = []
        for topic in self.params["wait_for_subscribers"]:
            name = topic if topic.startswith("/") else f"{self.get_namespace().rstrip('/')}/{topic}"
            if name not in publishers:
                raise ConfigError(f"parameter 'wait_for_subscribers': '{topic}' is not a topic this node "
                                  f"publishes (expected one of {', '.join(sorted(publishers))})")
            wanted.append(publishers[name])
        if wanted:
            self.get_logger().info(f"waiting for subscribers on {', '.join(p.topic_name for p in wanted)}")
        while self.context.ok() and not all(p.get_subscription_count() for p in wanted):
            executor.spin_once(0.05)

    def _check(self, v: dict) -> None:
        for i, line in enumerate(v["faults"]):
            try:
                FaultSchedule([line])
            except ConfigError as exc:
                raise ConfigError(f"parameter 'faults' entry {i}: {exc}") from None
        rate = v["physics_rate"]
        for key in ("sensors.imu_rate", "sensors.sonar_rate", "sensors.odom_rate", "clock_rate"):
            ratio = rate / v[key]
            if abs(ratio - round(ratio)) > 1e-9:
                raise ConfigError(f"parameter '{key}': {v[key]:g} Hz must divide physics_rate ({rate:g} Hz)")
        ratio = v["sensors.imu_rate"] / v["clock_rate"]
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"parameter 'clock_rate': {v['clock_rate']:g} Hz must divide sensors.imu_rate "
                              f"({v['sensors.imu_rate']:g} Hz): /clock goes out with IMU samples")
        if v["sensors.sonar_min_range"] >= v["sensors.sonar_max_range"]:
            raise ConfigError("parameter 'sensors.sonar_min_range' must be below sensors.sonar_max_range")

    # ------------------------------------------------------------ messages
    def _build_messages(self) -> None:
        p, c = self.params, self.sensor_config
        self.imu_msg = Imu()
        self.imu_msg.header.frame_id = p["base_frame"]
        self.imu_msg.orientation_covariance = list(np.diag([np.radians(c.angle_noise_deg) ** 2] * 3).ravel())
        self.imu_msg.angular_velocity_covariance = list(
            np.diag([np.radians(c.gyro_noise_deg_s) ** 2] * 3).ravel())
        self.imu_msg.linear_acceleration_covariance = list(np.diag([c.accel_noise ** 2] * 3).ravel())
        self.range_msg = Range()
        self.range_msg.header.frame_id = p["sonar_frame"]
        self.range_msg.radiation_type = Range.ULTRASOUND
        self.range_msg.field_of_view = float(np.radians(c.sonar_field_of_view_deg))
        self.range_msg.min_range, self.range_msg.max_range = float(c.sonar_min_range), float(c.sonar_max_range)
        self.odom_msg = Odometry()
        self.odom_msg.header.frame_id = p["odom_frame"]
        self.odom_msg.child_frame_id = p["base_frame"]
        pos_var, ang_var = c.odom_position_noise ** 2, np.radians(c.odom_angle_noise_deg) ** 2
        self.odom_msg.pose.covariance = list(np.diag([pos_var] * 3 + [ang_var] * 3).ravel())
        vel_var, rate_var = c.odom_velocity_noise ** 2, np.radians(c.odom_rate_noise_deg_s) ** 2
        self.odom_msg.twist.covariance = list(np.diag([vel_var] * 3 + [rate_var] * 3).ravel())
        self.clock_msg = Clock()
        # The busy topics go out as CDR bytes (wire.py): templates of the messages above.
        self.imu_wire = ImuWire(self.imu_msg)
        self.odom_wire = OdometryWire(self.odom_msg)
        self.motor_wire = JointStateWire(ROTOR_NAMES, p["base_frame"])

    def _on_command(self, raw: bytes) -> None:
        """A rotor-speed command (JointState as CDR bytes, see wire.py)."""
        sec, nanosec, names, _, velocity, _ = decode_joint_state(raw)
        speeds = self._parse_command(names, velocity)
        if speeds is None:
            self.rejected_commands += 1
            return
        self.command[0] = speeds
        self.last_command_ns = self.step * self.dt_ns
        self.last_command_stamp = sec * 1_000_000_000 + nanosec
        sample = self._pending.pop(self.last_command_stamp, None)
        if sample is not None:
            if not self.stats["answered"]:
                self._forget_unmatched(self.last_command_stamp)
            self.stats["answered"] += 1
            now = time.monotonic()
            self.latency.record(now - sample[0])
            self.latency_from_publish.record(now - sample[1])
        if self.params["lockstep"] and self.last_command_stamp == self._awaiting and not self.in_lockstep:
            self.in_lockstep = True
            self.get_logger().info("controller answering: stepping in lockstep")

    def _on_fault(self, msg: String) -> None:
        text = msg.data.strip()
        if text == "clear":
            self.faults.faults.clear()
            self._apply_plant_faults(self.step * self.dt_ns / 1e9)     # the plant's own rotors again
            self.get_logger().warning("faults cleared")
            return
        try:
            fault = self.faults.add(text)
        except ConfigError as exc:
            self.get_logger().error(f"fault refused: {exc}")
            return
        self.get_logger().warning(f"fault scheduled: {fault}")

    def _parse_command(self, names: list[str], vel: list[float]):
        """Speeds in rotor order, or None: four finite speeds >= 0, named rotor_1..4 (any order) or unnamed."""
        if len(vel) != 4:
            return None
        if names and names != self._rotor_names:
            if len(names) != 4 or set(names) != set(ROTOR_NAMES):
                return None
            vel = [vel[names.index(n)] for n in ROTOR_NAMES]
        if not all(0.0 <= v < math.inf for v in vel):       # NaN fails too
            return None
        top = self.vehicle.rotor_speed_max
        return [min(v, top) for v in vel]

    _rotor_names = list(ROTOR_NAMES)

    # ------------------------------------------------------------ loop
    _awaiting = -1

    def _emit(self, sensor: str, t_ns: int, publisher, values, pack, blank) -> bool:
        """Publish a sensor sample through the faults active on it; False when nothing went out now.

        ``pack(values, stamp_ns)`` makes what is published (a message or CDR bytes), ``blank(values, v)``
        the sample with its readings replaced by ``v`` (NaN, Inf faults).
        """
        kinds = {f.kind: f for f in self.faults.sensor(sensor, t_ns / 1e9)} if self.faults.faults else {}
        if "dropout" in kinds:
            return False
        if "stuck" in kinds:
            values = self._stuck.setdefault(sensor, values)      # the reading at the start, restamped
        else:
            self._stuck.pop(sensor, None)
            if "nan" in kinds or "inf" in kinds:
                values = blank(values, math.nan if "nan" in kinds else math.inf)
        out = pack(values, self.stamp_offset_ns + t_ns)
        if "delay" in kinds:
            due = t_ns + int(kinds["delay"].args["delay"] * 1e9)
            self._delayed.append((due, publisher, out if isinstance(out, bytes) else copy.deepcopy(out)))
            return False
        self._out(publisher, out)
        return True

    def _out(self, publisher, msg) -> None:
        """Publish now, or into the outbox when the sample is prepared ahead of its time."""
        if self._outbox is None:
            publisher.publish(msg)
        else:
            self._outbox.append((publisher, msg))

    def _pack_imu(self, sample, stamp_ns: int) -> bytes:
        q, rates, f = sample
        return self.imu_wire.pack(*divmod(stamp_ns, 1_000_000_000), q, rates, f)

    def _pack_range(self, distance: float, stamp_ns: int) -> Range:
        stamp(stamp_ns, self.range_msg.header.stamp)
        self.range_msg.range = distance
        return self.range_msg

    def _pack_odom(self, sample, stamp_ns: int) -> bytes:
        return self.odom_wire.pack(*divmod(stamp_ns, 1_000_000_000), *sample)

    def _expire_pending(self, now: float) -> None:
        """Samples unanswered for longer than the latency histogram holds: missing (late)."""
        limit = now - self.latency.limit
        while self._pending:
            stamp_key = next(iter(self._pending))
            if self._pending[stamp_key][1] > limit:
                return
            del self._pending[stamp_key]
            if self.stats["answered"]:       # before the first answer no controller listens yet
                self.latency.record_missing()
                self.latency_from_publish.record_missing()

    def _forget_unmatched(self, first_answered: int) -> None:
        """On the first answer: samples sent before the one answered went out before the controller
        took any (its subscription not yet matched, or the node still starting); not its misses."""
        for stamp_key in [k for k in self._pending if k < first_answered]:
            del self._pending[stamp_key]

    def _flush_delayed(self, t_ns: int) -> None:
        due = [d for d in self._delayed if d[0] <= t_ns]
        self._delayed = [d for d in self._delayed if d[0] > t_ns]
        for _, publisher, msg in due:
            self._out(publisher, msg)

    def _apply_plant_faults(self, t: float) -> None:
        """Rotor and gust faults onto the plant (only called while a fault is scheduled; "clear" resets)."""
        scale = self.faults.rotor_effectiveness(t)
        self.plant.k[0] = self.plant_rotors.k * scale
        self.plant.alpha[0] = self.plant_rotors.alpha * scale
        self.plant.external_wrench[0] = self.faults.wrench(t)

    def _noise_scale(self, sensor: str, t: float) -> float:
        bursts = [f.args["scale"] for f in self.faults.sensor(sensor, t) if f.kind == "noise_burst"]
        return max(bursts) if bursts else 1.0

    def publish_due(self, ahead: bool = False) -> bool:
        """Publish the sonar and IMU samples due at the current step; True when an IMU sample went out now.

        ``ahead``: only prepare them (sensor models, faults, encoding) into the outbox, for
        :meth:`send_prepared` to publish at their time; True when an IMU sample is among them.

        The IMU sample goes out as early as it can: the controller's answer to it is the critical path.
        Odometry, motor speeds, /clock and diagnostics wait for :meth:`publish_after`. In real time
        that comes once the answer is in (or the wait for it ended), so the tracker and the nodes'
        clocks do not compete with the controller for the CPU meanwhile: on two cores that halved the
        share of late commands. In lockstep it comes at once, in the controller's shadow, as the
        simulator has nothing else to do until the answer (and a recorder then stamps each command
        on a clock that already shows its sample's time). The samples are drawn in a fixed order
        (sonar, odometry, IMU), the order of the offline simulation, so one seed gives one run.
        """
        t_ns = self.step * self.dt_ns
        t = t_ns / 1e9
        x = self.state
        self._outbox = []         # everything goes out together, the IMU sample last
        if self.faults.faults:
            self._apply_plant_faults(t)
        if self._delayed:
            self._flush_delayed(t_ns)
        if self.step % self.sonar_every == 0:
            extra = (self._noise_scale("sonar", t) - 1.0) * self.sensor_config.sonar_noise
            distance = float(self.sensors.sonar(x)[0] + extra * self.sensors.rng.standard_normal())
            self._emit("sonar", t_ns, self.sonar_pub, distance, self._pack_range, lambda r, v: v)
        odom = None
        if self.step % self.odom_every == 0:
            pos, q, v_body, rates = self.sensors.odometry(x)
            odom = (pos[0].tolist(), q[0].tolist(), v_body[0].tolist(), rates[0].tolist())
        q, rates, f = self.sensors.imu(x, self.plant.accel)
        burst = self._noise_scale("imu", t) if self.faults.faults else 1.0
        if burst != 1.0:
            c, rng = self.sensor_config, self.sensors.rng
            rates = rates + (burst - 1.0) * np.radians(c.gyro_noise_deg_s) * rng.standard_normal((1, 3))
            f = f + (burst - 1.0) * c.accel_noise * rng.standard_normal((1, 3))
        # Whether the sample before this one was answered: only then is an answer worth busy-waiting for
        # (no controller, or a driver checker sending commands at its own pace, answers none).
        self._answering = self.last_command_stamp == self._awaiting
        self._prepared_stamp = self.stamp_offset_ns + t_ns      # awaited once sent
        self._imu_out = self._emit("imu", t_ns, self.imu_pub, (q[0].tolist(), rates[0].tolist(), f[0].tolist()),
                                   self._pack_imu, lambda s, v: (s[0], [v] * 3, [v] * 3))
        self._after = (t_ns, odom, x[0, ROTOR].tolist() if odom is not None else None)
        self.stats["imu_samples"] += 1
        return self._imu_out if ahead else self.send_prepared()

    _after = None
    _answering = False
    _outbox: list | None = None     # (publisher, message) prepared by publish_due(ahead=True)
    _imu_out = False

    def send_prepared(self) -> bool:
        """Publish what :meth:`publish_due` prepared; True when an IMU sample went out."""
        if self._outbox is None:
            return False
        outbox, self._outbox = self._outbox, None
        self._awaiting = self._prepared_stamp
        sent_at = time.monotonic()
        for publisher, msg in outbox:
            publisher.publish(msg)
        if self._imu_out:   # callbacks run on this thread only: the answer cannot come before this line
            self._expire_pending(sent_at)
            self._pending[self._awaiting] = (sent_at if self._due_at is None else min(self._due_at, sent_at),
                                             sent_at)
        return self._imu_out

    def publish_after(self) -> None:
        """What :meth:`publish_due` left for after the answer: odometry, motor speeds, /clock, diagnostics."""
        if self._after is None:
            return
        (t_ns, odom, speeds), self._after = self._after, None
        if odom is not None:
            self._emit("odom", t_ns, self.odom_pub, odom, self._pack_odom, lambda s, v: ([v] * 3,) + s[1:])
            self.motor_pub.publish(self.motor_wire.pack(*divmod(self.stamp_offset_ns + t_ns, 1_000_000_000),
                                                        speeds))
        if self.clock_pub is not None and self.step % self.clock_every == 0:
            stamp(self.stamp_offset_ns + t_ns, self.clock_msg.clock)
            self.clock_pub.publish(self.clock_msg)
        if t_ns % 1_000_000_000 == 0:
            self._publish_diagnostics(t_ns)

    def _publish_diagnostics(self, t_ns: int) -> None:
        values = {"mode": "lockstep" if self.in_lockstep else "real time", "sim_time_s": f"{t_ns / 1e9:.3f}",
                  "real_time_factor": f"{t_ns / 1e9 / max(time.monotonic() - self._wall_start, 1e-9):.3f}",
                  "rejected_commands": str(self.rejected_commands), **{k: str(v) for k, v in self.stats.items()}}
        if self.latency.n:
            lat, pub = self.latency.summary(), self.latency_from_publish.summary()
            values.update(latency_median_ms=f"{lat['median_ms']:.4f}", latency_p99_ms=f"{lat['p99_ms']:.4f}",
                          latency_max_ms=f"{lat['max_ms']:.4f}", late_command_share=f"{lat['late_share']:.6f}",
                          latency_samples=str(lat["samples"]), latency_missing=str(lat["missing"]),
                          latency_from_publish_median_ms=f"{pub['median_ms']:.4f}",
                          latency_from_publish_p99_ms=f"{pub['p99_ms']:.4f}")
        publish_status(self, self.diag_pub, DiagnosticStatus.OK, values["mode"], values, self.vehicle.name,
                       stamp(self.stamp_offset_ns + t_ns))

    def _poll_command(self, executor, end: float) -> None:
        """Busy-take the command answering the IMU sample just sent, until ``end`` (monotonic) at most.

        The answer comes within a fraction of a millisecond; taking it in a loop (yielding the CPU
        between tries) beats a wait that puts this thread to sleep and has the middleware wake it.
        """
        executor.poll(lambda: self.last_command_stamp == self._awaiting, end, [self.command_sub])

    def integrate(self) -> None:
        t_ns = self.step * self.dt_ns
        if t_ns - self.last_command_ns > self.params["command_timeout"] * 1e9:
            self.command[:] = 0.0          # watchdog: no fresh command, motors off
            if not self._watchdog_tripped and self.last_command_ns > 0:
                self.stats["watchdog_stops"] += 1
                self.stats["watchdog_stop_at_s"] = t_ns / 1e9
                self.stats["last_command_at_s"] = self.last_command_ns / 1e9
                self.get_logger().warning(f"no command for {self.params['command_timeout']:g} s: motors stopped")
            self._watchdog_tripped = True
        else:
            self._watchdog_tripped = False
        for _ in range(self.imu_every):
            self.state = self.plant.step(self.state, self.command, out=self.state)
        self.step += self.imu_every

    def spin_test_stand(self, executor) -> None:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import BatteryState

        p = self.params
        stand = TestStand(self.vehicle, self.plant_rotors, {k[len("test_stand."):]: v for k, v in p.values.items()
                                                            if k.startswith("test_stand.")}, self.sensors.rng)
        speed_pub = self.create_publisher(JointState, "test_stand/rotor_speed", 100)
        wrench_pub = self.create_publisher(WrenchStamped, "test_stand/wrench", 100)
        power_pub = self.create_publisher(BatteryState, "test_stand/power", 100)
        speed_msg, wrench_msg, power_msg = JointState(), WrenchStamped(), BatteryState()
        power_msg.voltage, power_msg.present = float(p["test_stand.voltage"]), True
        dt = self.imu_every * self.dt_ns / 1e9
        wall0 = time.monotonic()
        self.get_logger().info(f"test stand: {len(stand.p['speeds'])} speeds per rotor, "
                               f"{stand.duration:g} s of sweep")
        announced = False
        while self.context.ok():
            t_ns = self.step * self.dt_ns
            if self.clock_pub is not None and self.step % self.clock_every == 0:
                stamp(self.stamp_offset_ns + t_ns, self.clock_msg.clock)
                self.clock_pub.publish(self.clock_msg)
            for sample in stand.advance(dt):
                frame = f"rotor_{sample.rotor}"
                for m in (speed_msg, wrench_msg, power_msg):
                    stamp(self.stamp_offset_ns + t_ns, m.header.stamp)
                    m.header.frame_id = frame
                speed_msg.name, speed_msg.velocity = [frame], [sample.speed]
                wrench_msg.wrench.force.z, wrench_msg.wrench.torque.z = sample.thrust, sample.torque
                power_msg.current = sample.power / power_msg.voltage
                speed_pub.publish(speed_msg)
                wrench_pub.publish(wrench_msg)
                power_pub.publish(power_msg)
            if stand.done and not announced:
                announced = True
                self.get_logger().info("test stand: sweep finished")
            self.step += self.imu_every
            target = wall0 + self.step * self.dt_ns / 1e9 / p["real_time_factor"]
            executor.spin_once(timeout_sec=0.0)
            while self.context.ok() and (left := target - time.monotonic()) > 0:
                executor.spin_once(timeout_sec=left)

    def spin(self) -> None:
        executor = LeanExecutor(self)
        try:
            if self.params["mode"] == "test_stand":
                self.spin_test_stand(executor)
            else:
                self._spin_flight(executor)
        finally:
            executor.shutdown()

    def _spin_flight(self, executor: LeanExecutor) -> None:
        p = self.params
        self._wait_for_subscribers(executor)
        period = self.imu_every * self.dt_ns / 1e9
        wall0 = time.monotonic()
        sim0 = 0.0
        while self.context.ok():
            t_ns = self.step * self.dt_ns
            sent = self.send_prepared() if self._outbox is not None else self.publish_due()
            if p["lockstep"] and self.in_lockstep:
                self.publish_after()          # while the controller computes
            if p["lockstep"] and self.in_lockstep and sent:
                deadline = time.monotonic() + p["lockstep_timeout"]
                self._poll_command(executor, time.monotonic() + p["command_poll"])
                while self.last_command_stamp != self._awaiting and self.context.ok():
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        self.get_logger().warning(
                            f"no command answered the IMU sample at t = {t_ns / 1e9:.3f} s within "
                            f"{p['lockstep_timeout']:g} s: holding the last command, stepping in real time")
                        self.in_lockstep = False
                        self.stats["lockstep_timeouts"] += 1
                        wall0, sim0 = time.monotonic(), t_ns / 1e9
                        break
                    executor.spin_once(timeout_sec=remaining)
                if self.in_lockstep:
                    wall0, sim0 = time.monotonic(), (t_ns / 1e9) + period
                self._due_at = None
                self.integrate()
                continue
            # Real time. The answer is waited for until shortly before the next sample is due; then
            # the plant steps and the next sample is prepared, so at its time it only has to be sent.
            # (An answer later than that acts from the next step on, as a late command would.)
            target = wall0 + ((t_ns / 1e9) + period - sim0) / p["real_time_factor"]
            prepare_by = target - p["real_time_spin"] - PREPARE_LEAD_S
            if sent:
                if self._answering:
                    self._poll_command(executor, min(time.monotonic() + p["command_poll"], prepare_by))
                while (self.last_command_stamp != self._awaiting and self.context.ok()
                       and (left := prepare_by - time.monotonic()) > 0):
                    executor.spin_once(timeout_sec=left)
            self.publish_after()            # once answered: not competing with the controller
            self.integrate()
            self.publish_due(ahead=True)
            self._due_at = target           # the next sample's place on the wall clock
            served, spin = False, p["real_time_spin"]
            while self.context.ok() and (left := target - time.monotonic()) > spin:
                executor.spin_once(timeout_sec=left - spin)
                served = True
            if not served:                  # already late: still take what arrived
                executor.spin_once(timeout_sec=0.0)
            while time.monotonic() < target:
                pass


def main(args=None) -> int:
    return run_node("simulator", Simulator, (__doc__, SCHEMA, TOPICS), spin=lambda node: node.spin(), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
