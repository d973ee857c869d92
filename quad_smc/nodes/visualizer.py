"""`visualizer`: the flight as RViz and Foxglove draw it.

Publishes visualization_msgs/MarkerArray on ``visualization`` in the odometry's frame (``odom``), at
``rate`` Hz of wall time, stamped with the latest odometry sample: the body and arms at the odometry's
pose (the simulator's motion capture, or a driver's), each rotor coloured by its share of the commanded
thrust (brighter: more), the setpoint, the path flown and the mission's targets. Publishes
``visualization/attitude_error`` (setpoint - odometry roll, pitch, yaw [deg]) for the error plots. It
reads only topics, so it draws a hardware flight as it draws a simulated one (quad_smc.plots.scene
holds the drawing, ROS-free).
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from quad_sim.rotation import quat_to_euler, wrap_angle
from quad_sim.vehicle import load_vehicle

from ..plots.scene import Scene
from ..ros.node import SchemaParameters, run_node
from ..stack.parameters import VISUALIZER_SCHEMA

SCHEMA = VISUALIZER_SCHEMA

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes odom                        nav_msgs/Odometry        SensorDataQoS
             command/motor_speed         sensor_msgs/JointState   SensorDataQoS
             setpoint                    geometry_msgs/PoseStamped reliable, depth 10
  publishes  visualization               visualization_msgs/MarkerArray  frame of odom (odom)
             visualization/attitude_error geometry_msgs/Vector3Stamped   roll, pitch, yaw error [deg]"""

KINDS = {name: getattr(Marker, name) for name in
         ("CUBE", "CYLINDER", "SPHERE", "LINE_LIST", "LINE_STRIP", "SPHERE_LIST", "TEXT_VIEW_FACING")}


def targets(p: dict) -> dict[str, tuple]:
    """The mission's targets by name: the waypoints, or the hover point (mission none: none)."""
    if p["mission"] == "none":
        return {}
    if p["mission"] == "hover":
        return {"hover": tuple(p["hover_position"])}
    return {n: (p["waypoints.x"][i], p["waypoints.y"][i], p["waypoints.z"][i])
            for i, n in enumerate(p["waypoints.names"])}


class Visualizer(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("visualizer", **options)
        self.params = p = SchemaParameters(self, SCHEMA, read_only=("executor",))
        self.scene = Scene(load_vehicle(p["vehicle"]), targets(p.values), p["path_points"], p["path_spacing"])
        self.header = None
        self.setpoint_rpy = None
        self.pub = self.create_publisher(MarkerArray, "visualization", 1)
        self.error_pub = self.create_publisher(Vector3Stamped, "visualization/attitude_error", 10)
        self.create_subscription(Odometry, "odom", self._on_odom, qos_profile_sensor_data)
        self.create_subscription(JointState, "command/motor_speed", self._on_command, qos_profile_sensor_data)
        self.create_subscription(PoseStamped, "setpoint", self._on_setpoint, 10)
        self.create_timer(1.0 / p["rate"], self._publish)
        self.get_logger().info(f"drawing {self.scene.vehicle.name} on visualization at {p['rate']:g} Hz")

    def _on_odom(self, msg: Odometry) -> None:
        q, pos = msg.pose.pose.orientation, msg.pose.pose.position
        self.scene.odometry((pos.x, pos.y, pos.z), (q.w, q.x, q.y, q.z))
        self.header = msg.header
        if self.setpoint_rpy is not None:
            err = np.degrees(wrap_angle(self.setpoint_rpy - quat_to_euler(np.array([[q.w, q.x, q.y, q.z]]))[0]))
            out = Vector3Stamped()
            out.header = msg.header
            out.vector.x, out.vector.y, out.vector.z = (float(e) for e in err)
            self.error_pub.publish(out)

    def _on_command(self, msg: JointState) -> None:
        if len(msg.velocity) == len(self.scene.speeds):
            self.scene.command(msg.velocity)

    def _on_setpoint(self, msg: PoseStamped) -> None:
        q, pos = msg.pose.orientation, msg.pose.position
        self.scene.setpoint_at((pos.x, pos.y, pos.z))
        self.setpoint_rpy = quat_to_euler(np.array([[q.w, q.x, q.y, q.z]]))[0]

    def _publish(self) -> None:
        if self.header is None:
            return                                   # no frame and no pose to draw in yet
        array = MarkerArray()
        for s in self.scene.shapes():
            m = Marker(ns=s.ns, id=s.id, type=KINDS[s.kind], action=Marker.ADD, text=s.text)
            m.header = self.header
            m.pose.position.x, m.pose.position.y, m.pose.position.z = s.position
            o = m.pose.orientation
            o.w, o.x, o.y, o.z = s.orientation
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s.scale)
            m.color = ColorRGBA(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
            m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in s.points]
            array.markers.append(m)
        self.pub.publish(array)


def main(args=None) -> int:
    return run_node("visualizer", Visualizer, (__doc__, SCHEMA, TOPICS), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
