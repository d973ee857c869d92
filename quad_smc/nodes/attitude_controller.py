"""`attitude_controller`: attitude and altitude control on IMU and sonar samples.

One rotor-speed command per IMU sample, stamped with that sample's stamp. Starts disarmed (motors at
zero). ``arm`` (std_srvs/SetBool) arms or disarms and clears a latched emergency stop or failsafe;
``emergency_stop`` (std_srvs/Trigger) stops the motors and latches; so does an attitude beyond
``max_tilt_deg``. Every change of mode goes out on ``mode`` (std_msgs/String, latched): the tracker starts
its mission when it reads ``armed``. Armed without a setpoint yet, the rotors idle at ``rotor_speed_min``.
Samples with NaN, Inf or impossible values are rejected and counted; a silent IMU or sonar starts the
failsafe (docs/safety.md).
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from quad_sim.config import ConfigError
from quad_sim.vehicle import load_vehicle

from ..control.gains import GAIN_SCHEMA, gains_file, load_gains, uses_default_gains
from ..control.runtime import WATCH_PERIOD_S, ControllerRuntime, seen_at
from ..ros.cdr_codecs import decode_imu_into, decode_pose_stamped, decode_range
from ..ros.cdr_codecs import warm_up as warm_up_codecs
from ..ros.diagnostics import log_events, mode_level, publish_status
from ..ros.executors import own_executor
from ..ros.lockstep import InputAcks, TraceFile, input_qos
from ..ros.message_codecs import codecs
from ..ros.messages import ROTOR_NAMES, stamp_ns
from ..ros.node import SchemaParameters, descriptor, run_node
from ..ros.pacing import without_other_end
from ..ros.qos import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS
from ..ros.realtime import RealTimeHold
from ..ros.fused_wire import FusedWire
from ..ros.timers import ClockTimer, NodeTime
from ..rotors.identification import load_rotor_model
from ..stack.parameters import (CONTROLLER_NODE_SCHEMA as NODE_SCHEMA, CONTROLLER_SCHEMA as SCHEMA,
                                CONTROLLER_STRUCTURAL as STRUCTURAL, CONTROLLER_VEHICLE as VEHICLE)

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes imu/data            sensor_msgs/Imu        SensorDataQoS (reliable, depth 10 under use_sim_time)
             sonar/range         sensor_msgs/Range      SensorDataQoS
             odom                nav_msgs/Odometry      SensorDataQoS; only with altitude_source odometry or fused
             setpoint            geometry_msgs/PoseStamped  attitude (orientation) and altitude (position.z)
             fence               std_msgs/String        the tracker's geofence verdict (latched): "" inside, else why
  publishes  command/motor_speed sensor_msgs/JointState one per IMU sample, stamp = the sample's stamp
             mode                std_msgs/String        on every change (latched): disarmed, armed, landing,
                                                        failsafe, emergency_stop
             input_ack           std_msgs/Header        under use_sim_time, one per input taken (lockstep.py)
             /diagnostics        diagnostic_msgs/DiagnosticArray
  services   arm                 std_srvs/SetBool       true: arm (after the pre-arm checks), false: disarm;
                                                        arm_at and land_at do both at a stated simulated time
             land                std_srvs/Trigger       descend at descent_rate, disarm on touchdown
             emergency_stop      std_srvs/Trigger       motors off at once, latched until re-armed
             force_disarm        std_srvs/Trigger       disarm also in the air (arm false is refused there)"""


class AttitudeController(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("attitude_controller", **options)
        self.declare_parameter(VEHICLE.name, VEHICLE.default, descriptor(VEHICLE, read_only=True))
        self.vehicle = load_vehicle(VEHICLE.check(self.get_parameter(VEHICLE.name).value))
        # Defaults: the shipped gains named like the vehicle, else the default gains; a params file overrides them.
        gains_path = gains_file(self.vehicle.name)
        try:
            defaults = load_gains(gains_path)
        except ConfigError:
            defaults = {}
        self.params = p = SchemaParameters(self, GAIN_SCHEMA + NODE_SCHEMA, defaults=defaults,
                                           read_only=STRUCTURAL, on_change=self._retune)
        model = load_rotor_model(p["model_file"]) if p["model_file"] else None
        self.runtime = ControllerRuntime(self.vehicle, p.values, p["imu_rate"], model=model)
        self.runtime.warm_up()
        warm_up_codecs()
        self._graph_missing = list(p["wait_for_graph"]) if self.get_parameter("use_sim_time").value else []
        self._graph_said = False
        # Commands at a stated tick of simulated time (`quad-smc fly --arm-at`): the same runtime call offline.
        self.runtime.schedule(arm_at=p["arm_at"] if p["arm_at"] >= 0 else None,
                              land_at=p["land_at"] if p["land_at"] >= 0 else None)
        self._imu = np.zeros(11)          # the IMU sample, reused; the runtime reads q, w, f as views of it
        self._sample = (self._imu[:4].reshape(1, 4), self._imu[5:8].reshape(1, 3), self._imu[8:].reshape(1, 3))
        self._time = NodeTime(self)
        self._last_imu_ns = -1
        self._range = np.zeros(1)                                                  # the sonar's, reused
        self.imu_arrived_at: float | None = None     # wall (monotonic) time of the last IMU sample
        self.imu_interval = 0.0                      # wall time between the last two IMU samples [s]
        self.command_wire = codecs(p["cdr_codec"])["joint_state"](ROTOR_NAMES)
        self._fused_wire = FusedWire.of(self.command_wire, self.runtime)   # None: the samples stage by stage
        self.command_pub = self.create_publisher(JointState, "command/motor_speed", COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.mode_pub = self.create_publisher(String, "mode", LATCHED_QOS)
        self._mode_sent = self._mode_after_sample = self._refused = ""
        self._publish_mode()
        self.inputs, sensor_qos = InputAcks(self, p["cdr_codec"]), input_qos(self, SENSOR_QOS)
        self.create_subscription(Imu, "imu/data", self._on_imu, sensor_qos, raw=p["cdr_codec"])
        self.create_subscription(Range, "sonar/range", self._on_sonar, sensor_qos, raw=p["cdr_codec"])
        if p["altitude_source"] != "sonar":             # odometry's z corrects the altitude too (or alone)
            self.create_subscription(Odometry, "odom", self._on_odom, sensor_qos)
        self.create_subscription(PoseStamped, "setpoint", self._on_setpoint, 10, raw=p["cdr_codec"])
        self.create_subscription(String, "fence", self._on_fence, LATCHED_QOS)
        self.create_service(SetBool, "arm", self._on_arm)
        self.create_service(Trigger, "land", self._on_land)
        self.create_service(Trigger, "emergency_stop", self._on_estop)
        self.create_service(Trigger, "force_disarm", self._on_force_disarm)
        without_other_end(self, p["wait_for_graph"], check="wait_for_graph")
        # On the node clock: simulated time under use_sim_time (timers.py: why not rclpy timers then).
        self.clock_timers = [ClockTimer(self, p["diagnostics_period"], self._publish_diagnostics),
                       ClockTimer(self, WATCH_PERIOD_S, self._watch_sensors)]
        self.inputs.acknowledge_clock(self, lambda now_ns: now_ns == self._last_imu_ns)   # after the watch
        self.real_time = RealTimeHold(self, p["cpu_wake_latency_us"], p["thread_priority"])
        self.trace_file = TraceFile(self, self.runtime, p["timeseries"])
        if uses_default_gains(self.vehicle.name):
            self.get_logger().info(f"vehicle '{self.vehicle.name}' has no gains file of its name: defaults from "
                                   f"{gains_path} (a params file's values take precedence)")
        self.get_logger().info(f"controller '{p['controller']}' for vehicle '{self.vehicle.name}', "
                               f"rotor model {'from ' + p['model_file'] if model else 'nominal'}; disarmed")

    def destroy_node(self):
        self.real_time.close()
        self.trace_file.write()
        for timer in (*self.clock_timers, self.inputs, self._time):
            timer.destroy()
        super().destroy_node()

    def _retune(self, values: dict) -> None:
        self.runtime.retune(values)
        self.get_logger().info(f"gains updated (controller '{values['controller']}')")

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _seen_at(self, stamp: int) -> int:
        return seen_at(self._time.now_ns(), stamp, self.params["sensor_timeout"], self._time.sim_time)

    def _on_imu(self, raw: bytes) -> None:
        """One IMU sample (CDR bytes or a message: cdr_codec, ros.cdr_codecs) in, one command out, stamped like it."""
        arrived, last = time.monotonic(), self.imu_arrived_at
        self.imu_interval, self.imu_arrived_at = self.imu_interval if last is None else arrived - last, arrived
        # Little-endian bytes of a steady or idle sample: decoded, flown, answered in one call (ros/fused_wire.py).
        stamp = FusedWire.stamp(raw) if self._fused_wire is not None else None
        sec, nanosec = stamp or decode_imu_into(raw, self._imu)
        t_ns = sec * 1_000_000_000 + nanosec         # seconds as offline: integer ns / 1e9
        if self._graph_missing and self._graph_incomplete():
            return                                   # in lockstep the simulator sends this sample again
        if t_ns != self._last_imu_ns:                # a sample sent again (a lockstep start): answered again,
            self._last_imu_ns = t_ns                 # not taken twice
            rt, t, seen = self.runtime, t_ns / 1e9, self._seen_at(t_ns)
            fused = rt.fused_sample(t, seen) if stamp else None
            verdicts = self._fused_wire(*fused, raw, self._imu, seen) if fused else None
            if verdicts is None:
                if stamp:
                    decode_imu_into(raw, self._imu)
                rt.imu(t, seen, *self._sample)
            else:
                rt.fused_done(t, seen, *verdicts, *self._sample[1:])
                if verdicts == (0, 0) and rt.mode == self._mode_sent and not rt.events:
                    self.command_pub.publish(self._fused_wire.command())      # as computed
                    return
        self._publish_command(sec, nanosec)

    def _graph_incomplete(self) -> bool:
        """Whether a topic of ``wait_for_graph`` still lacks its other end (said once, and once it has it)."""
        self._graph_missing = without_other_end(self, self._graph_missing)
        if self._graph_missing and not self._graph_said:
            self._graph_said = True
            self.get_logger().info(f"answering no IMU sample until {', '.join(self._graph_missing)} have their "
                                   f"other ends in the graph (wait_for_graph)")
        elif not self._graph_missing and self._graph_said:
            self.get_logger().info("wait_for_graph: every topic has its other end; answering the IMU")
        return bool(self._graph_missing)

    def _on_sonar(self, raw: bytes) -> None:
        """A sonar range (CDR bytes or a message: cdr_codec, ros.cdr_codecs)."""
        sec, nanosec, self._range[0] = decode_range(raw)
        t_ns = sec * 1_000_000_000 + nanosec
        if self.inputs.new("sonar/range", t_ns):
            self.runtime.sonar(t_ns, self._seen_at(t_ns), self._range)
        self.inputs.acknowledge("sonar/range", sec, nanosec)

    def _on_odom(self, msg: Odometry) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        if self.inputs.new("odom", t_ns):
            self.runtime.odometry(t_ns, self._seen_at(t_ns), np.array([msg.pose.pose.position.z]))
        self.inputs.acknowledge("odom", msg.header.stamp.sec, msg.header.stamp.nanosec)

    def _on_setpoint(self, raw: bytes) -> None:
        """Attitude (orientation) and altitude (position.z) wanted, PoseStamped as CDR bytes; the tracker
        stamps it with the odometry sample it answers."""
        sec, nanosec, position, orientation = decode_pose_stamped(raw)
        t_ns = sec * 1_000_000_000 + nanosec
        if self.inputs.new("setpoint", t_ns):
            self.runtime.setpoint(t_ns / 1e9, self._seen_at(t_ns), position[2], orientation)
        self.inputs.acknowledge("setpoint", sec, nanosec)

    def _on_fence(self, msg: String) -> None:
        """The tracker's geofence verdict ("" inside, else how the vehicle is outside; it has the odometry)."""
        if self.runtime.fence(self.runtime.last_sample_t, [msg.data]):
            self._publish_mode()
        self._log_events()

    def _watch_sensors(self) -> None:
        now = self._time.now_ns()        # the clock this ClockTimer was run on, not read again
        if self.runtime.watch(now):
            self._publish_command(*divmod(now, 1_000_000_000))   # keep the motors' watchdog fed
        elif self.runtime.mode != self._mode_sent:                # a landing for want of setpoints
            self._publish_mode()
        self._log_events()

    def _publish_command(self, sec: int, nanosec: int) -> None:
        rt = self.runtime
        if rt.mode != self._mode_sent:      # every path that changes the mode ends here or below; before the
            if rt.mode == "armed" and rt.armed_at_wall is None:     # command, so that it leaves first
                rt.armed_at_wall = time.time()                      # armed by arm_at: a report only
            self._publish_mode()
        self.command_pub.publish(self.command_wire.pack(sec, nanosec, rt.command[0].tolist()))
        if rt.events:
            self._log_events()

    def _log_events(self) -> None:
        log_events(self, self.runtime.events)

    def _publish_mode(self) -> None:
        if self.runtime.mode != self._mode_sent:       # the IMU sample the new mode acts after
            self._mode_after_sample = f"{self.runtime.last_sample_t:.3f}"
        self._mode_sent = self.runtime.mode
        self.mode_pub.publish(String(data=self._mode_sent))

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        """true: arm after the pre-arm checks (armed already: success, nothing reset); false: disarm, refused in
        the air (force_disarm forces it)."""
        rt = self.runtime
        ok, message = rt.request_arm(self._now(), time.time()) if request.data else rt.request_disarm()
        return self._answer(response, ok, message)

    def _on_force_disarm(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(response, *self.runtime.request_disarm(force=True))

    def _on_land(self, request: Trigger.Request, response: Trigger.Response):
        """Success: the vehicle lands (or is down) with its motors off at the end; not in an emergency stop."""
        return self._answer(response, *self.runtime.request_land())

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response):
        self.runtime.stop("requested on the emergency_stop service")
        return self._answer(response, True, f"emergency stop latched after the IMU sample at t = "
                            f"{self.runtime.last_sample_t:.3f} s; re-arm to fly")

    def _answer(self, response, ok: bool, message: str):
        """A service's answer, logged (a refusal once per reason), and the mode it leaves published."""
        response.success, response.message = ok, message
        if ok or message != self._refused:
            log_events(self, [("info" if ok else "warning", message)])   # one call per severity: rclpy's rule
        self._refused = "" if ok else message
        self._log_events()
        self._publish_mode()
        return response

    def _publish_diagnostics(self) -> None:
        mode, reason = self.runtime.mode, self.runtime.reason
        values = {**self.runtime.diagnostics(self._now()), "mode_after_sample_s": self._mode_after_sample}
        publish_status(self, self.diag_pub, mode_level(mode), mode + (f": {reason}" if reason else ""), values,
                       self.vehicle.name)

    def spin(self) -> None:
        """Serve callbacks; from ``imu_poll`` before the next IMU sample is due, poll for it instead of sleeping.

        Only while samples come at their period on the wall clock (the last interval at least 3/4 of it): in
        lockstep they come as fast as the stack runs, and a poll at this node's real-time priority would take
        the CPU the simulator and the tracker need to send the next one.
        """
        executor = own_executor(self)
        period, window = 1.0 / self.params["imu_rate"], self.params["imu_poll"]
        try:
            while self.context.ok():
                last = self.imu_arrived_at
                if window <= 0 or last is None or self.imu_interval < 0.75 * period:
                    executor.spin_once(1.0)
                    continue
                expected = last + period
                if (left := expected - window - time.monotonic()) > 0:
                    executor.spin_once(left)          # returns early on any message, the IMU's too
                elif not executor.poll(lambda: self.imu_arrived_at != last, expected + window):  # noqa: B023
                    executor.spin_once(1.0)           # a late sample: sleep on it (timers served too)
        finally:
            executor.shutdown()


def main(args=None) -> int:
    return run_node("attitude_controller", AttitudeController, (__doc__, SCHEMA, TOPICS),
                    spin=lambda node: node.spin(), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
