"""`simulator`: the plant as a ROS 2 node. It owns /clock.

Each IMU period it publishes /clock and the sensor samples that fall due, then integrates the physics
(1 kHz RK4) over the period with the latest rotor-speed command; the plant, the sensors, the faults and the
sample schedule are :class:`quad_sim.runtime.SimRuntime`. With ``lockstep: true`` it first waits for the
command answering its latest IMU sample (matched by stamp), so a run is repeatable and can go faster than
real time; simulated time holds at the first sample until a controller answers it, and once one has, while
none answers (a controller killed, a timeout) it steps on the wall clock at ``real_time_factor``. A command
watchdog stops the motors when no command has arrived for ``command_timeout`` of simulated time. The thrust
stand is its own node, ``test_stand``; a fleet's vehicles are ``fleet_simulator``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import Header, String

from quad_sim.config import ConfigError
from quad_sim.runtime import SimRuntime, sensor_config
from quad_sim.vehicle import load_vehicle

from ..offline.metrics import AnswerLatency
from ..ros.cdr_codecs import CommandReader, decode_header, warm_up
from ..ros.diagnostics import publish_status
from ..ros.lockstep import ACK_QOS, TraceFile, stream_qos
from ..ros.message_codecs import codecs
from ..ros.messages import ROTOR_NAMES, sensor_templates, stamp, tf_publishers
from ..ros.node import SchemaParameters, run_node
from ..ros.pacing import resend_awaited, send_prepared, spin_flight
from ..ros.qos import CLOCK_QOS, SENSOR_QOS
from ..ros.realtime import RealTimeHold
from ..ros.sample_wire import SampleWire
from ..ros.vehicle_link import prepare_samples, prepare_wire, publish_samples
from ..rotors.identification import load_rotor_model
from ..stack.parameters import SIMULATOR_SCHEMA as SCHEMA, check_simulator

STRUCTURAL = tuple(p.name for p in SCHEMA)   # changing any of them needs a restart

TOPICS = """topics (relative to the node's namespace, default /quad):
  publishes  imu/data            sensor_msgs/Imu        500 Hz  frame base_link
             sonar/range         sensor_msgs/Range       50 Hz  frame sonar_link (ULTRASOUND, REP-117)
             odom                nav_msgs/Odometry      100 Hz  odom -> base_link
             motor_speeds        sensor_msgs/JointState 100 Hz  measured rotor speeds [rad/s]
             /clock              rosgraph_msgs/Clock    100 Hz (clock_rate)
             /diagnostics        diagnostic_msgs/DiagnosticArray  1 Hz of simulated time
  subscribes command/motor_speed sensor_msgs/JointState         rotor_1..rotor_4 velocity [rad/s]
             faults/inject       std_msgs/String                one fault line (docs/safety.md) or 'clear'"""

_NOT_SAMPLED = (-1, 0)


class Simulator(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("simulator", **options)
        self.params = p = SchemaParameters(self, SCHEMA, read_only=STRUCTURAL, cross_check=check_simulator)
        self.vehicle = load_vehicle(p["vehicle"])
        truth = load_rotor_model(p["truth_file"]) if p["truth_file"] else self.vehicle.rotor_set(p["rotor_set"])
        self.sim = SimRuntime(self.vehicle, truth, sensor_config(p.values), np.random.default_rng(p["seed"]),
                              p["physics_rate"], faults=p["faults"], command_timeout=p["command_timeout"],
                              initial_position=p["initial_position"],
                              initial_euler=(0.0, 0.0, math.radians(p["initial_yaw_deg"])))
        self.clock_every = int(round(p["physics_rate"] / p["clock_rate"]))
        self.last_command_stamp, self.rejected_commands, self.in_lockstep = -1, 0, False
        self.stats = dict.fromkeys("imu_samples answered lockstep_timeouts input_timeouts watchdog_stops".split(), 0)
        # Per input of lockstep_inputs, the stamps sent and not yet acknowledged by the controller.
        self.awaited_inputs: dict[str, set[int]] = ({topic: set() for topic in p["lockstep_inputs"]}
                                                    if p["lockstep"] else {})
        self.latency = AnswerLatency()
        self._due_at: float | None = None           # wall time the next sample is due (real time only)
        self.imu_msg, self.range_msg, self.odom_msg = sensor_templates(self.sim.config, p["base_frame"],
                                                                       p["odom_frame"], p["sonar_frame"])
        codec = codecs(p["cdr_codec"])        # the topics as CDR bytes (cdr_codecs.py), from the templates above
        self.imu_wire, self.odom_wire = codec["imu"](self.imu_msg), codec["odometry"](self.odom_msg)
        self.range_wire, self.clock_wire = codec["range"](self.range_msg), codec["clock"]()
        self.motor_wire = codec["joint_state"](ROTOR_NAMES, p["base_frame"])
        self.read_command, self._command_row = CommandReader(self.vehicle.rotor_speed_max), self.sim.command[0]
        self._lockstep = p["lockstep"]
        self.imu_pub = self.create_publisher(Imu, "imu/data", stream_qos(self.sim.config.imu_rate))
        self.sonar_pub = self.create_publisher(Range, "sonar/range", stream_qos(self.sim.config.sonar_rate))
        self.odom_pub = self.create_publisher(Odometry, "odom", stream_qos(self.sim.config.odom_rate))
        self.motor_pub = self.create_publisher(JointState, "motor_speeds", stream_qos(self.sim.config.odom_rate))
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if p["publish_clock"] else None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.tf_pub, tf_msg = tf_publishers(self, p["base_frame"], p["odom_frame"], p["sonar_frame"]) \
            if p["publish_tf"] else (None, None)
        self.tf_wire = codec["transform"](tf_msg) if tf_msg is not None else None
        self.wire = SampleWire.of(self)      # the fused sampling writes into it (None: stage by stage)
        self._wall_start = time.monotonic()
        self.command_sub = self.create_subscription(JointState, "command/motor_speed", self._on_command,
                                                    SENSOR_QOS, raw=p["cdr_codec"])
        self.create_subscription(String, "faults/inject", self._on_fault, 10)
        if self.awaited_inputs:
            self.ack_sub = self.create_subscription(Header, "input_ack", self._on_ack, ACK_QOS, raw=p["cdr_codec"])
        self.sim.warm_up()
        warm_up()
        # Without /clock the simulator stamps like a hardware driver: system time (ROS time; set again when the
        # flight starts, pacing.spin_flight).
        self.stamp_offset_ns = 0 if p["publish_clock"] else time.time_ns()
        self.trace_file = TraceFile(self, self.sim, p["timeseries"])
        # In lockstep the simulator busy-waits on each answer: at a real-time priority that would starve
        # every ordinary process (the tracker, a monitor) on a small machine, and pacing needs none.
        self.real_time = RealTimeHold(self, p["cpu_wake_latency_us"], 0 if p["lockstep"] else p["thread_priority"])
        if p["lockstep"] and p["thread_priority"] > 0:
            self.get_logger().info(f"thread_priority {p['thread_priority']} not taken: in lockstep the simulator "
                                   f"busy-waits on each answer and stays at ordinary priority")
        pace = "lockstep" if p["lockstep"] else f"real time x{p['real_time_factor']:g}"
        self.get_logger().info(f"vehicle '{self.vehicle.name}' with rotor truth "
                               f"'{p['truth_file'] or p['rotor_set']}', {p['physics_rate']:g} Hz physics, {pace}")

    def destroy_node(self):
        self.real_time.close()
        self.trace_file.write()
        super().destroy_node()

    def _on_command(self, raw: bytes) -> None:
        """A rotor-speed command (JointState as CDR bytes or a message: cdr_codec, cdr_codecs.py)."""
        stamp_ns = self.read_command(raw, self._command_row)
        if stamp_ns is None:
            self.rejected_commands += 1
            return
        self.sim.command_written()
        self.last_command_stamp = stamp_ns
        if self.latency.answered_by(stamp_ns, time.monotonic()):
            self.stats["answered"] += 1
        if self._lockstep and stamp_ns == self._awaiting and not self.in_lockstep:
            self.in_lockstep = True
            self.get_logger().info("controller answering: stepping in lockstep")

    def _on_ack(self, raw) -> None:
        """The controller took the input on ``frame_id`` stamped so (a Header, as CDR bytes or a message)."""
        sec, nanosec, topic = decode_header(raw)
        awaited = self.awaited_inputs.get(topic)
        if awaited is not None:
            awaited.discard(sec * 1_000_000_000 + nanosec)

    @property
    def inputs_awaited(self) -> bool:
        """Whether an input sent is not yet acknowledged."""
        return any(self.awaited_inputs.values())

    def send_inputs(self) -> bool:
        """In lockstep with ``lockstep_inputs``: send the sonar and odometry samples (with the motor speeds and
        /tf) that :meth:`publish_due` prepared before the IMU sample of their step, and await the controller's
        acknowledgements; True when some are awaited. Offline they are taken in that order too."""
        if not self.awaited_inputs or self._outbox is None:
            return False
        if not self._sonar_stamps and not self._after:      # the IMU sample alone (four steps in five)
            self._inputs = []
            return self.inputs_awaited
        offset, awaited = self.stamp_offset_ns, self.awaited_inputs
        self._inputs = [(p, m) for p, m in self._outbox if p is self.sonar_pub]
        self._outbox = [(p, m) for p, m in self._outbox if p is not self.sonar_pub]
        if "sonar/range" in awaited:
            awaited["sonar/range"].update(self._sonar_stamps)
        odometry = [offset + sample.stamp_ns for _, _, sample in self._after or () if sample.sensor == "odom"]
        for topic in ("odom", "setpoint"):
            if topic in awaited:
                awaited[topic].update(odometry)
        for publisher, msg in self._inputs:
            publisher.publish(msg)
        if self._after:
            self._inputs += self._publish_samples(self._after)
            self._after = []
        return self.inputs_awaited

    _inputs: list = []              # (publisher, message) of the inputs sent last, to send again at the start

    def resend_inputs(self) -> None:
        """Publish the inputs of the step again (same stamps): the hold at the start of a lockstep flight."""
        for publisher, msg in self._inputs:
            publisher.publish(msg)

    def _on_fault(self, msg: String) -> None:
        text = msg.data.strip()
        if text == "clear":
            self.sim.clear_faults()
            self.get_logger().warning("faults cleared")
            return
        try:
            fault = self.sim.add_fault(text)
        except ConfigError as exc:
            self.get_logger().error(f"fault refused: {exc}")
            return
        self.get_logger().warning(f"fault scheduled: {fault}")

    # ------------------------------------------------------------ loop
    _awaiting, _answering = -1, False
    _after: list | None = None      # odometry and motor speeds, sent after the answer
    _outbox: list | None = None     # (publisher, message) prepared by publish_due(ahead=True)
    _imu_out = False

    def publish_due(self, ahead: bool = False) -> bool:
        """Publish the sonar and IMU samples due at the current step; True when an IMU sample went out now.

        ``ahead``: only prepare them into the outbox, for :meth:`send_prepared` to publish at their
        time; True when an IMU sample is among them. The IMU sample goes out as early as it can (the
        controller's answer to it is the critical path); odometry, motor speeds, /clock and
        diagnostics wait for :meth:`publish_after` (BENCHMARKS.md: why), unless :meth:`send_inputs` sends the
        sonar and odometry ahead of the IMU sample (lockstep_inputs).
        """
        offset, sim = self.stamp_offset_ns, self.sim
        step, due = self._sampled
        self._sampled = _NOT_SAMPLED
        if step != sim.step:
            due = sim.sample_into(self.wire.buffer, self.wire.slots, offset) if self.wire is not None else 0
        outbox, after, sonar_stamps, imu, imu_ns = (prepare_wire(self, due, offset) if due
                                                    else prepare_samples(self, sim.samples(), offset))
        self._imu_out, imu_stamp = imu is not None, sim.t_ns if imu is None else imu_ns
        if imu is not None:
            self._prepared_imus = [(self.imu_pub, imu)]
        # Whether the sample before this one was answered: only then is an answer worth busy-waiting for
        # (no controller, or a driver checker sending commands at its own pace, answers none).
        self._answering = self.last_command_stamp == self._awaiting
        self._prepared_stamp = offset + imu_stamp          # awaited once sent
        self._outbox, self._after, self._sonar_stamps = outbox, after, sonar_stamps
        self.stats["imu_samples"] += 1
        return self._imu_out if ahead else self.send_prepared()

    send_prepared = send_prepared           # what publish_due prepared, then awaited (ros/pacing.py)
    resend_awaited = resend_awaited
    _awaited_msgs: list = []

    def publish_after(self) -> None:
        """What :meth:`publish_due` left for after the answer: odometry, motor speeds, /clock, diagnostics."""
        if self._after is None:
            return
        after, self._after = self._after, None
        if after:
            self._publish_samples(after)
        t_ns = self.sim.t_ns
        if self.clock_pub is not None and self.sim.step % self.clock_every == 0:
            if not self._imu_out and "/clock" in self.awaited_inputs:   # no command to wait for: the clock's ack
                self.awaited_inputs["/clock"].add(self.stamp_offset_ns + t_ns)
            self.clock_pub.publish(self.clock_wire.pack(*divmod(self.stamp_offset_ns + t_ns, 1_000_000_000)))
        if t_ns % 1_000_000_000 == 0:
            self._publish_diagnostics(t_ns)

    def _publish_samples(self, after: list) -> list:
        """Publish odometry (with its /tf) and motor speeds; the (publisher, message) pairs of the odometry."""
        return publish_samples(self, after, self.tf_pub)

    def _publish_diagnostics(self, t_ns: int) -> None:
        values = {"mode": "lockstep" if self.in_lockstep else "real time", "sim_time_s": f"{t_ns / 1e9:.3f}",
                  "real_time_factor": f"{t_ns / 1e9 / max(time.monotonic() - self._wall_start, 1e-9):.3f}",
                  "rejected_commands": str(self.rejected_commands), **{k: str(v) for k, v in self.stats.items()},
                  **self.latency.diagnostics()}
        publish_status(self, self.diag_pub, DiagnosticStatus.OK, values["mode"], values, self.vehicle.name,
                       stamp(self.stamp_offset_ns + t_ns))

    _sampled = _NOT_SAMPLED     # (step, what the fused step sampled at it (quad_sim.fused bits)) for publish_due

    def integrate(self) -> None:
        """Integrate one IMU period; with the fused step (``wire``) also sample the step reached, into the wire,
        for :meth:`publish_due`, which comes next with nothing between (both loops of ros/pacing.py)."""
        sim = self.sim
        if self.wire is None:
            stopped = sim.advance()
        else:
            stopped, due = sim.advance_into(self.wire.buffer, self.wire.slots, self.stamp_offset_ns)
            self._sampled = (sim.step, due)
        if stopped:
            self.stats["watchdog_stops"] += 1
            self.stats["watchdog_stop_at_s"] = (sim.step - sim.imu_every) * sim.dt_ns / 1e9
            self.stats["last_command_at_s"] = self.sim.last_command_ns / 1e9
            self.get_logger().warning(f"no command for {self.params['command_timeout']:g} s: motors stopped")

    def drive(self, executor) -> None:
        """The simulator's loop on ``executor``: its own, or a container's that holds other nodes too."""
        spin_flight(self, executor)


def main(args=None) -> int:
    return run_node("simulator", Simulator, (__doc__, SCHEMA, TOPICS), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
