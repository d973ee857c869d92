"""`position_tracker`: hover at a point or fly the waypoints, as attitude/altitude setpoints.

On every odometry sample it publishes ``setpoint`` (geometry_msgs/PoseStamped,
frame ``odom``): ``pose.orientation`` is the attitude wanted (roll, pitch from
the position loop, yaw from ``yaw_deg``), ``pose.position`` the reference
point, whose ``z`` is the altitude setpoint. A PoseStamped on ``goal``
replaces the mission with a hover at that pose. Mission progress goes to
/diagnostics on every arrival and once per ``diagnostics_period``.

The mission starts when the attitude controller reports ``armed`` on ``mode``
(``start_on_arming``), with a take-off above where the vehicle is then; until
then, and whenever the controller leaves ``armed`` (disarmed, failsafe,
emergency stop), the setpoint holds the vehicle where it is, level. A flight
armed late so climbs as one armed at once, not in a step to a reference point
that rose meanwhile.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import String

from quad_sim.config import ConfigError, Param
from quad_sim.rotation import quat_to_euler

from ..geofence import FENCE_SCHEMA, Geofence, check_limits
from ..tracker import TRACKER_SCHEMA, PositionTracker, check_waypoints, return_tracker
from .common import (LATCHED_QOS, SENSOR_BURST_QOS, THREAD_PRIORITY, RealTimeHold, SchemaParameters, publish_status,
                     run_node, spin_lean)
from .wire import PoseStampedWire, decode_odometry

SCHEMA = TRACKER_SCHEMA + FENCE_SCHEMA + (
    Param("gravity", "float", 9.81, "gravity used to turn accelerations into tilt [m/s^2]", low=0.1, high=30.0),
    Param("odom_frame", "str", "odom", "frame of the setpoint"),
    Param("diagnostics_period", "float", 1.0, "period of the mission report (node clock) [s]", low=0.05,
          high=60.0),
    Param("start_on_arming", "bool", True, "start the mission when the controller's mode turns armed (until "
          "then hold the vehicle where it is); false: at the first odometry sample, for a controller that "
          "publishes no mode"),
    replace(THREAD_PRIORITY, description=THREAD_PRIORITY.description + "; below the controller's, if both "
            "are raised: the setpoints must keep up (the simulator does not wait for them), the command first"),
)

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes odom        nav_msgs/Odometry          best effort, depth 100 (bursts in lockstep)
             mode        std_msgs/String            the controller's mode (latched): the mission runs while armed
             goal        geometry_msgs/PoseStamped  new hover goal at run time, in odom_frame, within the
                                                    altitude limits and the geofence (else refused)
  publishes  setpoint    geometry_msgs/PoseStamped  one per odometry sample
             fence       std_msgs/String            geofence verdict on every change (latched): "" inside, else why
             /diagnostics diagnostic_msgs/DiagnosticArray  mission progress"""


def _check(values: dict) -> None:
    try:
        check_limits(values)
        check_waypoints(values)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


class PositionTrackerNode(Node):
    def __init__(self):
        super().__init__("position_tracker")
        self.params = SchemaParameters(self, SCHEMA, read_only=("mission", "thread_priority", "start_on_arming"),
                                       cross_check=_check, on_change=self._retune)
        self.tracker: PositionTracker | None = None       # None: no mission running
        self.controller_mode = "unknown"
        self.flying = not self.params["start_on_arming"]  # the controller flies our setpoints
        self.reported = 0
        self.rejected = 0
        self.fence = Geofence(self.params.values)
        self.goals_refused, self.goal_refusal = 0, ""
        self.last_position: list[float] | None = None
        self.returning = False              # the controller's failsafe: flying back inside the fence, landing
        self.setpoint_wire = PoseStampedWire(self.params["odom_frame"])
        self.pub = self.create_publisher(PoseStamped, "setpoint", 10)
        self.fence_pub = self.create_publisher(String, "fence", LATCHED_QOS)
        self.breach = None                  # the last geofence verdict published ("" inside)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Odometry, "odom", self._on_odom, SENSOR_BURST_QOS, raw=True)
        if self.params["start_on_arming"]:
            self.create_subscription(String, "mode", self._on_mode, LATCHED_QOS)
        self.create_subscription(PoseStamped, "goal", self._on_goal, 10)
        self.create_timer(self.params["diagnostics_period"], self._publish_progress)
        self._warm_up()
        self.real_time = RealTimeHold(self, -1, self.params["thread_priority"])
        self.get_logger().info(f"mission '{self.params['mission']}'; waiting for odometry" +
                               (" and arming" if self.params["start_on_arming"] else ""))

    def _warm_up(self) -> None:
        """Load the tracker's compiled kernels now: on the first odometry sample that took a second of CPU
        in flight, beside a simulator and a controller that need it."""
        tracker = PositionTracker(self.params.values, np.zeros((1, 3)), self.params["gravity"])
        for t in (0.0, 0.01):
            tracker.update(t, np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)))

    def _retune(self, values: dict) -> None:
        self.fence = Geofence(values)
        if self.tracker is not None:
            self.tracker.p = values

    def _on_odom(self, raw: bytes) -> None:
        """An odometry sample (CDR bytes, see wire.py) in, a setpoint out with its stamp."""
        sec, nanosec, position, orientation, linear, _ = decode_odometry(raw)
        norm = math.hypot(*orientation)
        if not all(map(math.isfinite, (*position, *orientation, *linear))) or abs(norm - 1.0) > 0.01:
            self.rejected += 1
            return
        self.last_position = position
        breach = self.fence.breach(position)
        if breach != self.breach:           # on every change: the controller fails safe on leaving the fence
            self.breach = breach
            self.fence_pub.publish(String(data=breach))
        if not self.flying:
            # Hold: level at the vehicle's position (the carrot a mission would start from).
            half_yaw = math.radians(self.params["yaw_deg"]) / 2.0
            self.pub.publish(self.setpoint_wire.pack(sec, nanosec, position,
                                                     (math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw))))
            return
        pos = np.array([position])
        if self.tracker is None:
            self.tracker = PositionTracker(self.params.values, pos, self.params["gravity"])
            self.reported = 0
            self.get_logger().info(f"mission '{self.params['mission']}' starts at ({position[0]:.2f}, "
                                   f"{position[1]:.2f}, {position[2]:.2f}) m, t = {sec + nanosec * 1e-9:.3f} s")
        self.tracker.update(sec + nanosec * 1e-9, pos, np.array([orientation]) / norm, np.array([linear]))
        self.pub.publish(self.setpoint_wire.pack(sec, nanosec, self.tracker.carrot[0].tolist(),
                                                 self.tracker.setpoint_orientation[0].tolist()))
        if len(self.tracker.mission.arrivals[0]) > self.reported:
            self._report_arrivals()

    def _on_mode(self, msg: String) -> None:
        """The controller's mode: a mission runs while it is ``armed``; it restarts on the next arming."""
        self.controller_mode = msg.data
        if msg.data == "failsafe" and self.last_position is not None:
            self._return_inside()
            return
        self.returning = False
        flying = msg.data == "armed"
        if flying == self.flying:
            return
        self.flying = flying
        if flying:
            self.get_logger().info("controller armed: the mission starts at the next odometry sample")
        elif self.tracker is not None:
            self.tracker = None
            self.get_logger().info(f"controller {msg.data}: mission stopped, holding the vehicle where it is; "
                                   "it restarts on the next arming")
        self._publish_progress()

    def _return_inside(self) -> None:
        """The controller fails safe: hold where the vehicle is, or fly it back inside the geofence, while the
        controller descends (it takes these setpoints' attitude only after a fence breach)."""
        if self.returning:
            return
        self.tracker = return_tracker(self.params.values, self.fence, self.last_position, self.params["gravity"])
        point = self.tracker.mission.points[0, -1]
        self.returning = self.flying = True
        self.reported = 0
        self.get_logger().warning(f"controller in failsafe: holding at ({point[0]:.2f}, {point[1]:.2f}) m, inside "
                                  "the geofence, while it lands")
        self._publish_progress()

    def _report_arrivals(self) -> None:
        arrivals = self.tracker.mission.arrivals[0]
        for a in arrivals[self.reported:]:
            self.get_logger().info(f"waypoint {a.name} reached at t = {a.arrival_s:.2f} s "
                                   f"(distance during the hold: mean {a.error_m:.3f} m, max {a.max_error_m:.3f} m)")
        self.reported = len(arrivals)
        self._publish_progress()

    def _on_goal(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        pos = np.array([p.x, p.y, p.z])
        q = np.array([[o.w, o.x, o.y, o.z]])
        refusal = self.fence.goal_refusal(pos, q[0], msg.header.frame_id, self.params["odom_frame"])
        if refusal:
            self.goals_refused += 1
            self.goal_refusal = refusal
            self.get_logger().warning(f"goal refused: {refusal}")
            self._publish_progress()
            return
        if self.tracker is None or self.returning:
            self.get_logger().warning("goal rejected: no mission running (no odometry yet, or the controller "
                                      f"is not armed: mode {self.controller_mode})")
            return
        yaw = math.degrees(float(quat_to_euler(q)[0, 2]))
        self.tracker.set_goal(pos, yaw)
        self.get_logger().info(f"new goal ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f}) m")

    def _publish_progress(self) -> None:
        values = {"mission": self.params["mission"], "rejected_odom": str(self.rejected),
                  "controller_mode": self.controller_mode, "goals_refused": str(self.goals_refused),
                  "goal_refusal": self.goal_refusal}
        if self.tracker is None:
            message = "waiting for odometry" if self.flying else "holding: waiting for the controller to arm"
        else:
            mission, done = self.tracker.mission, bool(self.tracker.done[0])
            target = mission.names[self.tracker.index[0]]
            message = f"target {target}" + (" (done)" if done else "")
            values["target"] = target
            values["done"] = str(done).lower()
            for a in mission.arrivals[0]:
                values[f"waypoint {a.name}"] = (f"arrival_s={a.arrival_s:.3f} error_m={a.error_m:.4f} "
                                                f"max_error_m={a.max_error_m:.4f}")
        publish_status(self, self.diag_pub, DiagnosticStatus.OK, message, values)


def main(args=None) -> int:
    return run_node("position_tracker", PositionTrackerNode, (__doc__, SCHEMA, TOPICS),
                    spin=lambda node: spin_lean(node, lazy_topics=("/clock",)), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
