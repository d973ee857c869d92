"""`position_tracker`: hover at a point or fly the waypoints, as attitude/altitude setpoints.

On every odometry sample it publishes ``setpoint`` (geometry_msgs/PoseStamped,
frame ``odom``): ``pose.orientation`` is the attitude wanted (roll, pitch from
the position loop, yaw from ``yaw_deg``), ``pose.position`` the reference
point, whose ``z`` is the altitude setpoint. A PoseStamped on ``goal``
replaces the mission with a hover at that pose. Mission progress goes to
/diagnostics on every arrival and once per ``diagnostics_period``. The actions
``takeoff``, ``goto``, ``follow_path`` and ``land`` (quad_smc_interfaces) fly
operations with feedback, cancel and a result (quad_smc/ros/tracker_actions.py).

The mission starts when the attitude controller reports ``armed`` on ``mode``
(``start_on_arming``), with a take-off above where the vehicle is then; until
then, and whenever the controller leaves ``armed`` (disarmed, failsafe,
emergency stop), the setpoint holds the vehicle where it is, level. A flight
armed late so climbs as one armed at once, not in a step to a reference point
that rose meanwhile.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import Header, String

from ..mission.runtime import TrackerRuntime
from ..mission.tracker import PositionTracker
from ..ros.cdr_codecs import decode_odometry_into
from ..ros.cdr_codecs import warm_up as warm_up_codecs
from ..ros.diagnostics import log_events, publish_status
from ..ros.executors import spin_alone
from ..ros.lockstep import ACK_QOS, input_qos
from ..ros.message_codecs import codecs
from ..ros.node import SchemaParameters, run_node
from ..ros.qos import LATCHED_QOS, SENSOR_BURST_QOS
from ..ros.realtime import RealTimeHold
from ..ros.timers import ClockTimer
from ..stack.parameters import TRACKER_NODE_SCHEMA as SCHEMA
from ..stack.parameters import check_tracker

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes odom        nav_msgs/Odometry          best effort, depth 100; reliable under use_sim_time
             mode        std_msgs/String            the controller's mode (latched): the mission runs while armed
             goal        geometry_msgs/PoseStamped  new hover goal at run time, in odom_frame, within the
                                                    altitude limits and the geofence (else refused)
             separation  std_msgs/Header            a fleet's vehicles too close (frame_id: which): hold
  actions    takeoff, goto, follow_path, land       quad_smc_interfaces/action/Takeoff, GoTo, FollowPath, Land
                                                    (feedback at 10 Hz of simulated time)
  calls      land        std_srvs/Trigger           the controller's, for a Land goal's touchdown
  publishes  setpoint    geometry_msgs/PoseStamped  one per odometry sample, stamped like it (a refused sample:
                                                    the setpoint held)
             input_ack   std_msgs/Header            a separation notice taken (frame_id separation, its stamp)
             fence       std_msgs/String            geofence verdict on every change (latched): "" inside, else why
             /diagnostics diagnostic_msgs/DiagnosticArray  mission progress"""


class PositionTrackerNode(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("position_tracker", **options)
        self.params = p = SchemaParameters(self, SCHEMA, cross_check=check_tracker, on_change=self._retune,
                                           read_only=("mission", "thread_priority", "start_on_arming", "executor",
                                                      "cdr_codec"))
        self.runtime = TrackerRuntime(p.values, p["gravity"], start_on_arming=p["start_on_arming"])
        # Before any topic: a node in the graph is one that answers (in lockstep time runs once it listens).
        self._warm_up()
        self._odom = np.zeros(14)       # the odometry sample, reused (decode_odometry_into's layout); its views:
        self._sample = (self._odom[:3].reshape(1, 3), self._odom[3:7].reshape(1, 4), self._odom[8:11].reshape(1, 3))
        self.setpoint_wire = codecs(p["cdr_codec"])["pose"](p["odom_frame"])
        self.pub = self.create_publisher(PoseStamped, "setpoint", 10)
        self.fence_pub = self.create_publisher(String, "fence", LATCHED_QOS)
        self.breach = None                  # the last geofence verdict published ("" inside)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Odometry, "odom", self._on_odom, input_qos(self, SENSOR_BURST_QOS), raw=p["cdr_codec"])
        if p["start_on_arming"]:
            self.create_subscription(String, "mode", self._on_mode, LATCHED_QOS)
        self.create_subscription(PoseStamped, "goal", self._on_goal, 10)
        self.create_subscription(Header, "separation", self._on_separation, ACK_QOS)
        self.ack_pub = self.create_publisher(Header, "input_ack", ACK_QOS)
        self.progress_timer = ClockTimer(self, p["diagnostics_period"], self._publish_progress)   # node clock
        self.actions = self._serve_actions()
        self.real_time = RealTimeHold(self, -1, p["thread_priority"])
        self.get_logger().info(f"mission '{p['mission']}'; waiting for odometry" +
                               (" and arming" if p["start_on_arming"] else ""))

    def destroy_node(self):
        self.progress_timer.destroy()
        if self.actions is not None:
            self.actions.destroy()
        super().destroy_node()

    def _serve_actions(self):
        """The action servers, where the executor runs coroutines and quad_smc_interfaces was built."""
        try:
            from ..ros.tracker_actions import TrackerActions
            return TrackerActions(self, self.runtime)
        except ImportError as exc:
            self.get_logger().warning(f"no actions: quad_smc_interfaces is not built here ({exc}; make builds it)")
            return None

    @property
    def tracker(self) -> PositionTracker | None:
        return self.runtime.tracker

    def _warm_up(self) -> None:
        """Load the tracker's compiled kernels now: on the first odometry sample that took a second of CPU
        in flight, beside a simulator and a controller that need it."""
        tracker = PositionTracker(self.params.values, np.zeros((1, 3)), self.params["gravity"])
        for t in (0.0, 0.01):
            tracker.update(t, np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)))
        runtime, level = TrackerRuntime(self.params.values, self.params["gravity"]), np.array([[1.0, 0.0, 0.0, 0.0]])
        runtime.odometry(0.0, np.zeros((1, 3)), level, np.zeros((1, 3)))        # held
        runtime.start(np.zeros((1, 3)))
        runtime.odometry(0.01, np.zeros((1, 3)), level, np.zeros((1, 3)))       # a mission's, in one call
        warm_up_codecs()

    def _retune(self, values: dict) -> None:
        self.runtime.retune(values)

    def _log_events(self) -> None:
        log_events(self, self.runtime.events)

    def _on_odom(self, raw: bytes) -> None:
        """An odometry sample (CDR bytes or a message: cdr_codec, cdr_codecs.py) in, a setpoint out with its stamp."""
        sec, nanosec = decode_odometry_into(raw, self._odom)
        t_ns = sec * 1_000_000_000 + nanosec
        if t_ns == self._last_odom_ns:         # sent again (the start of a lockstep flight): answered again
            self.pub.publish(self._last_setpoint)
            return
        self._last_odom_ns = t_ns
        rt = self.runtime
        if rt.odometry(t_ns / 1e9, *self._sample) is None:
            # Refused (not finite, not a unit quaternion): the setpoint held, answering this sample all the
            # same (a lockstep simulator waits for an answer to each).
            self._publish_setpoint(sec, nanosec)
            return
        if rt.breaches[0] != self.breach:     # on every change: the controller fails safe on leaving the fence
            self.breach = rt.breaches[0]
            self.fence_pub.publish(String(data=self.breach))
        self._publish_setpoint(sec, nanosec)
        if rt.events:
            self._log_events()
        arrivals = rt.new_arrivals()
        for a in arrivals:
            self.get_logger().info(f"waypoint {a.name} reached at t = {a.arrival_s:.2f} s "
                                   f"(distance during the hold: mean {a.error_m:.3f} m, max {a.max_error_m:.3f} m)")
        if arrivals:
            self._publish_progress()
        if self.actions is not None:
            self.actions.after_sample(t_ns)
            if rt.events:
                self._log_events()

    _last_odom_ns = -1

    def _publish_setpoint(self, sec: int, nanosec: int) -> None:
        rt = self.runtime
        self._last_setpoint = self.setpoint_wire.pack(sec, nanosec, rt.position[0].tolist(), rt.orientation[0].tolist())
        self.pub.publish(self._last_setpoint)

    def _on_mode(self, msg: String) -> None:
        """The controller's mode: a mission runs while it is ``armed``; it restarts on the next arming."""
        if self.runtime.controller_mode(msg.data):
            self._log_events()
            self._publish_progress()
        if self.actions is not None:
            self.actions.mode_changed()

    def _on_goal(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        refused = self.runtime.goal([p.x, p.y, p.z], [o.w, o.x, o.y, o.z], msg.header.frame_id,
                                    self.params["odom_frame"])
        if refused:
            self.get_logger().warning(f"goal refused: {refused}")
            self._publish_progress()
        else:
            self.get_logger().info(f"new goal ({p.x:.2f}, {p.y:.2f}, {p.z:.2f}) m")

    def _on_separation(self, msg: Header) -> None:
        """The fleet's simulator: this vehicle and another came too close (``frame_id`` says which). Hold where
        the vehicle is; acknowledged, so that a lockstep step goes on once every tracker holds."""
        self.runtime.hold(f"separation: {msg.frame_id}")
        self._log_events()
        self.ack_pub.publish(Header(stamp=msg.stamp, frame_id="separation"))
        self._publish_progress()

    def _publish_progress(self) -> None:
        message, values = self.runtime.progress()
        publish_status(self, self.diag_pub, DiagnosticStatus.OK, message, values)


def main(args=None) -> int:
    return run_node("position_tracker", PositionTrackerNode, (__doc__, SCHEMA, TOPICS),
                    spin=spin_alone, argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
