"""Messages the nodes share: the rotors' joint names, stamps, message classes by name, and the sensor
messages' templates."""
from __future__ import annotations

import importlib
import math

import numpy as np

from quad_sim.vehicle import ROTOR_NAMES  # noqa: F401  the motors' joint names, for the nodes


def stamp(ns: int, msg=None):
    """A builtin_interfaces/Time of ``ns`` nanoseconds (into ``msg`` when given)."""
    if msg is None:
        from builtin_interfaces.msg import Time
        msg = Time()
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


def stamp_ns(t) -> int:
    """A builtin_interfaces/Time in nanoseconds."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def message_class(msgtype: str):
    """The rclpy message class of a type name such as ``sensor_msgs/msg/Imu``."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def sensor_templates(c, base_frame: str, odom_frame: str, sonar_frame: str):
    """The simulator's Imu, Range and Odometry with their frames and covariances (from the sensor config
    ``c``, a :class:`quad_sim.sensors.SensorConfig`), filled in once; samples change only their readings."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, Range
    imu = Imu()
    imu.header.frame_id = base_frame
    imu.orientation_covariance = list(np.diag([np.radians(c.angle_noise_deg) ** 2] * 3).ravel())
    imu.angular_velocity_covariance = list(np.diag([np.radians(c.gyro_noise_deg_s) ** 2] * 3).ravel())
    imu.linear_acceleration_covariance = list(np.diag([c.accel_noise ** 2] * 3).ravel())
    sonar = Range()
    sonar.header.frame_id = sonar_frame
    sonar.radiation_type = Range.ULTRASOUND
    sonar.field_of_view = float(np.radians(c.sonar_field_of_view_deg))
    sonar.min_range, sonar.max_range = float(c.sonar_min_range), float(c.sonar_max_range)
    odom = Odometry()
    odom.header.frame_id = odom_frame
    odom.child_frame_id = base_frame
    pos_var, ang_var = c.odom_position_noise ** 2, np.radians(c.odom_angle_noise_deg) ** 2
    odom.pose.covariance = list(np.diag([pos_var] * 3 + [ang_var] * 3).ravel())
    vel_var, rate_var = c.odom_velocity_noise ** 2, np.radians(c.odom_rate_noise_deg_s) ** 2
    odom.twist.covariance = list(np.diag([vel_var] * 3 + [rate_var] * 3).ravel())
    return imu, sonar, odom


def tf_publishers(node, base_frame: str, odom_frame: str, sonar_frame: str):
    """The simulator's /tf publisher and its one-transform message (odom -> base_link), having sent
    base_link -> sonar_link (the beam along the body's -z: REP-117's x along the beam) on /tf_static,
    latched as tf2's static broadcaster does; (None, None) without tf2_msgs."""
    publisher, messages = bodies_tf(node, odom_frame, [(base_frame, sonar_frame)])
    return publisher, messages[0] if messages else None


def bodies_tf(node, odom_frame: str, bodies: list[tuple[str, str]]):
    """The /tf publisher and one one-transform message (odom -> body) per body of ``bodies`` ((body frame,
    sonar frame) pairs: a fleet has one per vehicle), having sent every body -> sonar in one latched /tf_static
    message; (None, []) without tf2_msgs."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        node.get_logger().warning("tf2_msgs not found: no /tf (make builds it: interfaces/build.py)")
        return None, []
    from geometry_msgs.msg import TransformStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile
    static = node.create_publisher(TFMessage, "/tf_static", QoSProfile(depth=1,
                                                                      durability=DurabilityPolicy.TRANSIENT_LOCAL))
    sonars, messages = [], []
    for base_frame, sonar_frame in bodies:
        sonar = TransformStamped()
        sonar.header.frame_id, sonar.child_frame_id = base_frame, sonar_frame
        sonar.header.stamp = node.get_clock().now().to_msg()
        sonar.transform.rotation.w = sonar.transform.rotation.y = math.sqrt(0.5)    # 90 deg about y: x down
        sonars.append(sonar)
        body = TransformStamped()
        body.header.frame_id, body.child_frame_id = odom_frame, base_frame
        messages.append(TFMessage(transforms=[body]))
    static.publish(TFMessage(transforms=sonars))
    return node.create_publisher(TFMessage, "/tf", 100), messages
