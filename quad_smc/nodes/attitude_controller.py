"""`attitude_controller`: attitude and altitude control on IMU and sonar samples.

One rotor-speed command per IMU sample, stamped with that sample's stamp.
Starts disarmed (motors at zero). ``arm`` (std_srvs/SetBool) arms or disarms
and clears a latched emergency stop or failsafe; ``emergency_stop``
(std_srvs/Trigger) stops the motors and latches; so does an attitude beyond
``max_tilt_deg``. Every change of mode goes out on ``mode`` (std_msgs/String,
latched): the tracker starts its mission when it reads ``armed``. Armed
without a setpoint yet, the rotors idle at ``rotor_speed_min``. Samples with
NaN, Inf or impossible values are rejected and counted; a silent IMU or sonar
starts the failsafe (docs/safety.md).
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from quad_sim.config import ConfigError, Param
from quad_sim.rotation import quat_to_euler
from quad_sim.vehicle import load_vehicle

from ..controller import FlightController
from ..gains import GAIN_SCHEMA, gains_file, load_gains, uses_default_gains
from ..identification import asymmetry_from_integrals, load_rotor_model
from ..safety import SAFETY_SCHEMA, Supervisor, imu_sample_valid, range_sample_valid
from .common import (COMMAND_QOS, CPU_WAKE_LATENCY, LATCHED_QOS, ROTOR_NAMES, SENSOR_QOS, THREAD_PRIORITY,
                     RealTimeHold, SchemaParameters, descriptor, publish_status, run_node)
from .executor import LeanExecutor
from .simulator import stamp_ns
from .wire import JointStateWire, decode_imu, decode_pose_stamped

VEHICLE = Param("vehicle", "str", "large", "vehicle file: shipped name (large, small, micro, heavy) or path; "
                "its name picks the default gains, config/controllers/<name>.yaml, else default.yaml")
NODE_SCHEMA = (
    Param("model_file", "str", "", "identified rotor coefficients (model.k, model.alpha) for the mixer; "
          "empty = the vehicle's nominal coefficients"),
    Param("imu_rate", "float", 500.0, "IMU rate the filter and integrators are designed for [Hz]",
          low=10.0, high=2000.0),
    Param("diagnostics_period", "float", 1.0, "period of /diagnostics (node clock) [s]", low=0.05, high=60.0),
    Param("imu_poll", "float", 0.0003, "busy-take the subscriptions from this long before the next IMU sample is "
          "expected (one IMU period after the last) instead of sleeping to it, a sleeping (virtual) CPU waking "
          "late; only while samples come at their period (not in lockstep); 0 = always sleep [s, wall]",
          low=0.0, high=0.002),
    CPU_WAKE_LATENCY,
    THREAD_PRIORITY,
)
NODE_SCHEMA = NODE_SCHEMA + SAFETY_SCHEMA
SCHEMA = (VEHICLE,) + GAIN_SCHEMA + NODE_SCHEMA
STRUCTURAL = ("vehicle", "model_file", "imu_rate", "filter.enabled", "filter.order", "filter.cutoff_ratio",
              "altitude_observer_bandwidth", "diagnostics_period", "imu_poll", "cpu_wake_latency_us",
              "thread_priority")

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes imu/data            sensor_msgs/Imu        SensorDataQoS
             sonar/range         sensor_msgs/Range      SensorDataQoS
             setpoint            geometry_msgs/PoseStamped  attitude (orientation) and altitude (position.z)
             fence               std_msgs/String        the tracker's geofence verdict (latched): "" inside, else why
  publishes  command/motor_speed sensor_msgs/JointState one per IMU sample, stamp = the sample's stamp
             mode                std_msgs/String        on every change (latched): disarmed, armed, failsafe,
                                                        emergency_stop
             /diagnostics        diagnostic_msgs/DiagnosticArray
  services   arm                 std_srvs/SetBool
             emergency_stop      std_srvs/Trigger"""


class AttitudeController(Node):
    def __init__(self):
        super().__init__("attitude_controller")
        self.declare_parameter(VEHICLE.name, VEHICLE.default, descriptor(VEHICLE, read_only=True))
        vehicle_name = VEHICLE.check(self.get_parameter(VEHICLE.name).value)
        self.vehicle = load_vehicle(vehicle_name)
        # Defaults: the shipped gains named like the vehicle, else the default gains; a params file overrides them.
        gains_path = gains_file(self.vehicle.name)
        try:
            defaults = load_gains(gains_path)
        except ConfigError:
            defaults = {}
        self.params = SchemaParameters(self, GAIN_SCHEMA + NODE_SCHEMA, defaults=defaults, read_only=STRUCTURAL,
                                       on_change=self._retune)
        p = self.params
        self.model = load_rotor_model(p["model_file"]) if p["model_file"] else None
        self.supervisor = Supervisor(p.values)
        self.last_sample_t = 0.0       # stamp of the last IMU sample answered [s]
        self.setpoint_lag = self.setpoint_lag_max = math.nan    # IMU stamp - setpoint stamp [s]
        self.imu_arrived_at: float | None = None     # wall (monotonic) time of the last IMU sample
        self.imu_interval = 0.0                      # wall time between the last two IMU samples [s]
        self.last_echo = None          # node time of the last valid sonar echo [ns]
        self._silence_suspected = False
        self.armed_at = None
        self._new_controller()
        self._warm_up()
        self.estimator = self.ctrl.new_estimator(p.values, p["imu_rate"])
        self.reference: np.ndarray | None = None
        self.rejected = {"imu": 0, "imu_stuck": 0, "sonar": 0, "setpoint": 0}
        self._previous = None
        self._repeats = 0
        self.saturated_count = self.command_count = 0
        self.last = {"imu": None, "sonar": None, "setpoint": None}   # node time each was last seen [ns]
        self._last_sonar_ns = None
        self.command = (0.0,) * 4                      # rotor speeds last sent [rad/s]
        self.command_wire = JointStateWire(ROTOR_NAMES)
        self.command_pub = self.create_publisher(JointState, "command/motor_speed", COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.mode_pub = self.create_publisher(String, "mode", LATCHED_QOS)
        self._mode_sent = ""
        self._publish_mode()
        self.create_subscription(Imu, "imu/data", self._on_imu, SENSOR_QOS, raw=True)
        self.create_subscription(Range, "sonar/range", self._on_sonar, SENSOR_QOS)
        self.create_subscription(PoseStamped, "setpoint", self._on_setpoint, 10, raw=True)
        self.create_subscription(String, "fence", self._on_fence, LATCHED_QOS)
        self.create_service(SetBool, "arm", self._on_arm)
        self.create_service(Trigger, "emergency_stop", self._on_estop)
        self.create_timer(p["diagnostics_period"], self._publish_diagnostics)
        self.create_timer(0.01, self._watch_sensors)      # node clock: simulated time under use_sim_time
        self.real_time = RealTimeHold(self, p["cpu_wake_latency_us"], p["thread_priority"])
        if uses_default_gains(self.vehicle.name):
            self.get_logger().info(f"vehicle '{self.vehicle.name}' has no gains file of its name: defaults from "
                                   f"{gains_path} (a params file's values take precedence)")
        self.get_logger().info(f"controller '{p['controller']}' for vehicle '{self.vehicle.name}', "
                               f"rotor model {'from ' + p['model_file'] if self.model else 'nominal'}; disarmed")

    def destroy_node(self):
        self.real_time.close()
        super().destroy_node()

    def _warm_up(self) -> None:
        """Run the control path once at start-up, so the first real sample does not pay for first calls."""
        est = self.ctrl.new_estimator(self.params.values, self.params["imu_rate"])
        est.imu_update(np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)), np.array([[0.0, 0.0, 9.81]]))
        est.sonar_update(0.0, np.array([1.0]), 0.02)
        self.ctrl.update(0.0, est, np.array([[0.0, 0.0, 0.0, 1.0]]))
        self._new_controller()

    def _new_controller(self) -> None:
        self.ctrl = FlightController(self.vehicle, self.params.values, batch=1, rate=self.params["imu_rate"],
                                     model=self.model)

    @property
    def mode(self) -> str:
        return self.supervisor.mode

    def _retune(self, values: dict) -> None:
        self.ctrl.retune(values)
        self.supervisor.p = values
        self.get_logger().info(f"gains updated (controller '{values['controller']}')")

    # ------------------------------------------------------------ inputs
    def _on_imu(self, raw: bytes) -> None:
        """One IMU sample (CDR bytes, see :mod:`.wire`) in, one command out, stamped like the sample."""
        arrived = time.monotonic()
        if self.imu_arrived_at is not None:
            self.imu_interval = arrived - self.imu_arrived_at
        self.imu_arrived_at = arrived
        sec, nanosec, q, w, a = decode_imu(raw)
        if not imu_sample_valid(q, w, a):
            self.rejected["imu"] += 1
            self._publish_command(sec, nanosec)      # hold: answer the sample with the last command
            return
        sample = (q, w, a)
        self._repeats = self._repeats + 1 if sample == self._previous else 0
        self._previous = sample
        if 0 < self.params["imu_stuck_samples"] <= self._repeats:
            self.rejected["imu_stuck"] += 1       # a noisy sensor never repeats itself exactly: it is stuck
            self._publish_command(sec, nanosec)
            return
        now = self._seen_at(sec * 1_000_000_000 + nanosec)
        self.last["imu"] = now
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self.estimator.imu_update(np.array([[q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]]),
                                  np.array([w]), np.array([a]))
        t = sec + nanosec * 1e-9
        self.last_sample_t = t
        sup = self.supervisor
        if sup.mode == "armed":
            if self.armed_at is None and now > 0:     # a time to count from (a /clock came, or a stamp)
                self.armed_at = now
            since = self.last_echo if self.last_echo is not None else self.armed_at
            age = (now - since) / 1e9 if since is not None else 0.0
            if sup.check_sonar(t, age, float(self.estimator.altitude[0])):
                self.get_logger().error(f"FAILSAFE: {sup.reason}; descending level")
        if sup.mode in ("armed", "failsafe"):
            reference = sup.reference(t, self.reference, float(self.estimator.euler[0, 2]))
            if reference is None:
                self.command = (self.vehicle.rotor_speed_min,) * 4
            else:
                speeds = self.ctrl.update(t, self.estimator, reference)
                self.command = tuple(speeds[0].tolist())
                self.command_count += 1
                self.saturated_count += int(self.ctrl.saturated[0])
            tilt = sup.check_tilt(self.estimator.euler[0])
            if tilt:
                self._stop(tilt)
            elif sup.landed(float(self.estimator.altitude[0]), self._sonar_below_min):
                self.get_logger().info(f"{sup.reason}; motors off")
        self._publish_command(sec, nanosec)

    def spin(self) -> None:
        """Serve callbacks; from ``imu_poll`` before the next IMU sample is due, poll for it instead of sleeping.

        Only while samples come at their period on the wall clock (the last interval at least 3/4 of
        it): in lockstep they come as fast as the stack runs, and a poll at this node's real-time
        priority would take the CPU the simulator and the tracker need to send the next one.
        /clock is taken lazily: drained before each sample, and at least every 10 ms of wall time.
        """
        executor = LeanExecutor(self, ("/clock",))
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

    def _seen_at(self, stamp_ns: int) -> int:
        """When a sample counts as seen: on arrival, by this node's clock.

        Under simulated time that clock advances in /clock steps (``clock_rate``) and lags the
        samples by up to a step or two, so an age read from it could exceed the true silence. The
        simulator stamps samples on the timeline of /clock, so a stamp newer than the clock is taken
        instead (a delayed sample still counts from its arrival). Ages then read short by at most the
        clock's lag: a silence is caught that much late, never early. A stamp further ahead than
        ``sensor_timeout`` is no lag but another timeline (a driver stamping the system clock in a
        graph on simulated time): arrival counts, or silence would never show. On the wall clock a
        driver's stamps need not share this node's clock either, so arrival alone counts.
        """
        clock = self.get_clock()
        now = clock.now().nanoseconds
        if now < stamp_ns <= now + self.params["sensor_timeout"] * 1e9 and clock.ros_time_is_active:
            return stamp_ns
        return now

    def _watch_sensors(self) -> None:
        """A silent IMU: failsafe after sensor_timeout, motors off after imu_loss_timeout."""
        sup, last = self.supervisor, self.last["imu"]
        if sup.mode not in ("armed", "failsafe") or last is None:
            return
        now = self.get_clock().now().nanoseconds
        age = max(now - last, 0) / 1e9      # < 0: the clock behind the newest stamp
        if age <= self.params["sensor_timeout"]:
            self._silence_suspected = False
            return
        if not self._silence_suspected:
            # After a stall of this process the executor may run this timer before the samples that
            # queued meanwhile: confirm on the next tick, once they had their turn.
            self._silence_suspected = True
            return
        if sup.failsafe(now / 1e9, float(self.estimator.altitude[0]), f"IMU silent for {age:.3f} s"):
            self.get_logger().error(f"FAILSAFE: {sup.reason}; holding the rotors, then descending level")
        if age > self.params["imu_loss_timeout"]:
            self._stop(f"IMU silent for {age:.2f} s")
        self._publish_command(*divmod(now, 1_000_000_000))   # keep the motors' watchdog fed

    def _publish_command(self, sec: int, nanosec: int) -> None:
        if self.mode not in ("armed", "failsafe"):
            self.command = (0.0,) * 4
        self.command_pub.publish(self.command_wire.pack(sec, nanosec, self.command))
        if self.supervisor.mode != self._mode_sent:      # every path that changes the mode ends here or below
            self._publish_mode()

    def _publish_mode(self) -> None:
        self._mode_sent = self.supervisor.mode
        self.mode_pub.publish(String(data=self._mode_sent))

    _sonar_below_min = False

    def _on_sonar(self, msg: Range) -> None:
        r = msg.range
        if not range_sample_valid(r):
            self.rejected["sonar"] += 1
            return
        t_ns = stamp_ns(msg.header.stamp)
        period = 0.02 if self._last_sonar_ns is None else min(max((t_ns - self._last_sonar_ns) / 1e9, 0.001), 0.1)
        self._last_sonar_ns = t_ns
        self.last["sonar"] = self._seen_at(t_ns)
        self._sonar_below_min = r == -math.inf
        if r != math.inf:                 # +inf: no echo (REP-117); -inf: closer than min_range
            self.last_echo = self.last["sonar"]
        self.estimator.sonar_update(t_ns / 1e9, np.array([r]), period)

    def _on_setpoint(self, raw: bytes) -> None:
        """Attitude (orientation) and altitude (position.z) wanted, PoseStamped as CDR bytes."""
        sec, nanosec, position, orientation = decode_pose_stamped(raw)
        z = position[2]
        norm = math.hypot(*orientation)
        if not (all(map(math.isfinite, orientation)) and math.isfinite(z)) or abs(norm - 1.0) > 0.01:
            self.rejected["setpoint"] += 1
            return
        euler = quat_to_euler(np.array([orientation]) / norm)[0]
        self.reference = np.array([[euler[0], euler[1], euler[2], z]])
        self.last["setpoint"] = self.get_clock().now().nanoseconds
        # The outer loop's delay: the tracker stamps a setpoint with the odometry sample it answers.
        self.setpoint_lag = self.last_sample_t - (sec + nanosec * 1e-9)
        if self.mode == "armed" and not self.setpoint_lag <= self.setpoint_lag_max:     # also the first (nan)
            self.setpoint_lag_max = self.setpoint_lag

    def _on_fence(self, msg: String) -> None:
        """The tracker's geofence verdict ("" inside, else how the vehicle is outside; it has the odometry):
        leaving the fence starts the failsafe, and the tracker flies the vehicle back inside."""
        if self.mode not in ("armed", "failsafe"):
            return
        if self.supervisor.check_fence(self.last_sample_t, float(self.estimator.altitude[0]), msg.data):
            self.get_logger().error(f"FAILSAFE: {self.supervisor.reason}; back inside on the tracker's setpoints, "
                                    "then descending")
            self._publish_mode()

    # ------------------------------------------------------------ safety
    def _stop(self, reason: str) -> None:
        if self.supervisor.stop(reason):
            self.get_logger().error(f"EMERGENCY STOP: {reason}; motors off until re-armed")

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        if request.data:
            self._new_controller()          # fresh integrators for every flight
            self.setpoint_lag_max = math.nan
            self.supervisor.arm()
            # Armed before any IMU sample, this node's clock may not run yet (no /clock): the sonar's
            # silence then counts from the first sample, not from a clock that is about to jump.
            now = self.get_clock().now().nanoseconds
            if self.last["imu"] is not None:
                now = max(now, self.last["imu"])      # the newest sample's time, as the sonar's ages are
            self.armed_at = now if self.last["imu"] is not None and now > 0 else None
            response.message = "armed" + ("" if self.reference is not None else "; idling until a setpoint arrives")
        else:
            self.supervisor.disarm()
            response.message = "disarmed"
        response.message += f" after the IMU sample at t = {self.last_sample_t:.3f} s"
        self._publish_mode()
        self.get_logger().info(response.message)
        response.success = True
        return response

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response):
        self._stop("requested on the emergency_stop service")
        self._publish_mode()
        response.success = True
        response.message = (f"emergency stop latched after the IMU sample at t = {self.last_sample_t:.3f} s; "
                            "re-arm to fly")
        return response

    # ------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, str]:
        now = self.get_clock().now().nanoseconds

        def age(key):
            t = self.last[key]
            return "never" if t is None else f"{max(now - t, 0) / 1e9:.3f}"
        integ = self.ctrl.integral
        values = {
            "mode": self.mode, "reason": self.supervisor.reason, "controller": self.params["controller"],
            "saturation_share": f"{self.saturated_count / max(self.command_count, 1):.4f}",
            "imu_age_s": age("imu"), "sonar_age_s": age("sonar"), "setpoint_age_s": age("setpoint"),
            "rejected_imu": str(self.rejected["imu"]), "rejected_imu_stuck": str(self.rejected["imu_stuck"]),
            "rejected_sonar": str(self.rejected["sonar"]),
            "rejected_setpoint": str(self.rejected["setpoint"]),
            "setpoint_lag_s": f"{self.setpoint_lag:.4f}", "setpoint_lag_max_s": f"{self.setpoint_lag_max:.4f}",
            "roll_deg": f"{np.degrees(self.estimator.euler[0, 0]):.3f}",
            "pitch_deg": f"{np.degrees(self.estimator.euler[0, 1]):.3f}",
            "altitude_m": f"{self.estimator.altitude[0]:.3f}",
        }
        if integ is not None:
            for axis, v in zip(("roll", "pitch", "yaw", "altitude"), integ[0]):
                values[f"oc_integral_{axis}"] = f"{v:.5f}"
            # In hover the integral cancels the rotors' unknown torque: an estimate of their asymmetry.
            est = asymmetry_from_integrals(self.vehicle, integ[0])
            values["lift_asymmetry_roll"], values["lift_asymmetry_pitch"] = f"{est[0]:.5f}", f"{est[1]:.5f}"
        return values

    def _publish_diagnostics(self) -> None:
        level = {"armed": DiagnosticStatus.OK, "disarmed": DiagnosticStatus.OK,
                 "failsafe": DiagnosticStatus.WARN}.get(self.mode, DiagnosticStatus.ERROR)
        reason = self.supervisor.reason
        publish_status(self, self.diag_pub, level, self.mode + (f": {reason}" if reason else ""),
                       self.diagnostics(), self.vehicle.name)


def main(args=None) -> int:
    return run_node("attitude_controller", AttitudeController, (__doc__, SCHEMA, TOPICS),
                    spin=lambda node: node.spin(), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
