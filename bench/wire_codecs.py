"""The busy topics' messages encoded and decoded three ways, per lockstep step of one vehicle.

    python bench/wire_codecs.py       # microseconds per message and per step
    python bench/wire_codecs.py --json

* ``hand``: the nodes' own CDR codec (``quad_smc/ros/cdr_codecs.py``, ``cdr.py``): bytes from a template.
* ``rclpy``: rclpy's message objects filled as the nodes fill them with ``cdr_codec`` false
  (``message_codecs.py``), serialized and read back by ``rclpy.serialization`` (the work the middleware does
  for a message object).
* ``rosbags``: the rosbags typestore's dataclasses (ROS 2 Jazzy), ``serialize_cdr`` and ``deserialize_cdr``.

Each way encodes a sample (IMU, rotor command, odometry, setpoint, range) and decodes it into the numbers a
node reads. ``*_us_per_step``: the costs weighted by the messages of one 2 ms lockstep step (IMU and
command every step, odometry, motor speeds and setpoint at 100 Hz, range at 50 Hz). The composed mode's
own A/B is ``lockstep_rtf_composed`` against ``lockstep_rtf_composed_messages`` (``bench/run.py``); rosbags
has no node path, so its figure is this per-step estimate.
"""
from __future__ import annotations

import time

import numpy as np
import report

PER_STEP = {"imu": 1.0, "command": 1.0, "odometry": 0.2, "motors": 0.2, "setpoint": 0.2, "range": 0.1}
Q, W, F = (1.0, 0.01, -0.02, 0.03), (0.1, -0.2, 0.3), (0.4, -0.5, 9.81)


def _best_us(fn, n: int = 20000, repeats: int = 3) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def _hand() -> dict:
    from quad_smc.ros import cdr_codecs as c
    from quad_smc.ros.messages import ROTOR_NAMES, sensor_templates
    from quad_sim.sensors import SensorConfig
    imu_t, range_t, odom_t = sensor_templates(SensorConfig(), "base_link", "odom", "sonar_link")
    imu, odom, rng = c.ImuWire(imu_t), c.OdometryWire(odom_t), c.RangeWire(range_t)
    cmd, pose = c.JointStateWire(ROTOR_NAMES), c.PoseStampedWire("odom")
    decode_cmd = c.JointStateDecoder()
    return {
        "imu": lambda: c.decode_imu(imu.pack(1, 2, Q, W, F)),
        "command": lambda: decode_cmd(cmd.pack(1, 2, [400.0, 401.0, 402.0, 403.0])),
        "odometry": lambda: c.decode_odometry(odom.pack(1, 2, W, Q, F, W)),
        "motors": lambda: decode_cmd(cmd.pack(1, 2, [400.0, 401.0, 402.0, 403.0])),
        "setpoint": lambda: c.decode_pose_stamped(pose.pack(1, 2, W, Q)),
        "range": lambda: c.decode_range(rng.pack(1, 2, 1.0)),
    }


def _rclpy() -> dict:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu, JointState, Range

    from quad_smc.ros import message_codecs as m
    from quad_smc.ros.messages import ROTOR_NAMES, sensor_templates
    from quad_sim.sensors import SensorConfig
    imu_t, range_t, odom_t = sensor_templates(SensorConfig(), "base_link", "odom", "sonar_link")
    imu, odom, rng = m.ImuMessage(imu_t), m.OdometryMessage(odom_t), m.RangeMessage(range_t)
    cmd, pose = m.JointStateMessage(ROTOR_NAMES), m.PoseStampedMessage("odom")

    def read_imu(raw):
        x = deserialize_message(raw, Imu)
        o, w, a = x.orientation, x.angular_velocity, x.linear_acceleration
        return x.header.stamp.sec, (o.w, o.x, o.y, o.z), (w.x, w.y, w.z), (a.x, a.y, a.z)

    def read_odom(raw):
        x = deserialize_message(raw, Odometry)
        p, o, t = x.pose.pose.position, x.pose.pose.orientation, x.twist.twist
        return x.header.stamp.sec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z), (t.linear.x, t.linear.y, t.linear.z)

    def read_pose(raw):
        x = deserialize_message(raw, PoseStamped)
        p, o = x.pose.position, x.pose.orientation
        return x.header.stamp.sec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)

    def read_cmd(raw):
        x = deserialize_message(raw, JointState)
        return x.header.stamp.sec, list(x.name), list(x.velocity)

    return {
        "imu": lambda: read_imu(serialize_message(imu.pack(1, 2, Q, W, F))),
        "command": lambda: read_cmd(serialize_message(cmd.pack(1, 2, [400.0, 401.0, 402.0, 403.0]))),
        "odometry": lambda: read_odom(serialize_message(odom.pack(1, 2, W, Q, F, W))),
        "motors": lambda: read_cmd(serialize_message(cmd.pack(1, 2, [400.0, 401.0, 402.0, 403.0]))),
        "setpoint": lambda: read_pose(serialize_message(pose.pack(1, 2, W, Q))),
        "range": lambda: deserialize_message(serialize_message(rng.pack(1, 2, 1.0)), Range).range,
    }


def _rosbags() -> dict:
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Quat, Vec, Point = (T[f"geometry_msgs/msg/{n}"] for n in ("Quaternion", "Vector3", "Point"))
    Pose, Twist = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Twist"]
    cov9, cov36 = np.zeros(9), np.zeros(36)

    def header(frame):
        return Header(stamp=Time(sec=1, nanosec=2), frame_id=frame)

    def imu():
        msg = T["sensor_msgs/msg/Imu"](header=header("base_link"), orientation=Quat(x=Q[1], y=Q[2], z=Q[3], w=Q[0]),
                                       orientation_covariance=cov9, angular_velocity=Vec(x=W[0], y=W[1], z=W[2]),
                                       angular_velocity_covariance=cov9,
                                       linear_acceleration=Vec(x=F[0], y=F[1], z=F[2]),
                                       linear_acceleration_covariance=cov9)
        x = ts.deserialize_cdr(ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"), "sensor_msgs/msg/Imu")
        o, w, a = x.orientation, x.angular_velocity, x.linear_acceleration
        return x.header.stamp.sec, (o.w, o.x, o.y, o.z), (w.x, w.y, w.z), (a.x, a.y, a.z)

    def joints():
        msg = T["sensor_msgs/msg/JointState"](header=header(""), name=["rotor_1", "rotor_2", "rotor_3", "rotor_4"],
                                              position=np.zeros(0), velocity=np.array([400.0, 401.0, 402.0, 403.0]),
                                              effort=np.zeros(0))
        x = ts.deserialize_cdr(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"), "sensor_msgs/msg/JointState")
        return x.header.stamp.sec, list(x.name), x.velocity.tolist()

    def odometry():
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=Pose(position=Point(x=W[0], y=W[1], z=W[2]), orientation=Quat(x=Q[1], y=Q[2], z=Q[3], w=Q[0])),
            covariance=cov36)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=Twist(linear=Vec(x=F[0], y=F[1], z=F[2]), angular=Vec(x=W[0], y=W[1], z=W[2])), covariance=cov36)
        msg = T["nav_msgs/msg/Odometry"](header=header("odom"), child_frame_id="base_link", pose=pose, twist=twist)
        x = ts.deserialize_cdr(ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry")
        p, o, t = x.pose.pose.position, x.pose.pose.orientation, x.twist.twist
        return x.header.stamp.sec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z), (t.linear.x, t.linear.y, t.linear.z)

    def setpoint():
        msg = T["geometry_msgs/msg/PoseStamped"](header=header("odom"), pose=Pose(
            position=Point(x=W[0], y=W[1], z=W[2]), orientation=Quat(x=Q[1], y=Q[2], z=Q[3], w=Q[0])))
        x = ts.deserialize_cdr(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"), "geometry_msgs/msg/PoseStamped")
        p, o = x.pose.position, x.pose.orientation
        return x.header.stamp.sec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)

    def sonar():
        msg = T["sensor_msgs/msg/Range"](header=header("sonar_link"), radiation_type=0, field_of_view=0.5,
                                         min_range=0.02, max_range=4.0, range=1.0, variance=0.0)
        return ts.deserialize_cdr(ts.serialize_cdr(msg, "sensor_msgs/msg/Range"), "sensor_msgs/msg/Range").range

    return {"imu": imu, "command": joints, "odometry": odometry, "motors": joints, "setpoint": setpoint,
            "range": sonar}


def measure(n: int = 20000) -> dict:
    out = {}
    for way, calls in (("hand", _hand()), ("rclpy", _rclpy()), ("rosbags", _rosbags())):
        per_message = {topic: _best_us(fn, n) for topic, fn in calls.items()}
        out.update({f"codec_{way}_{topic}_us": v for topic, v in per_message.items()})
        out[f"codec_{way}_us_per_step"] = sum(per_message[t] * k for t, k in PER_STEP.items())
    return out


def show(r: dict) -> None:
    print(f"  {'message (encode + decode)':<26} {'hand':>8} {'rclpy':>8} {'rosbags':>8}  us")
    for topic in PER_STEP:
        print(f"  {topic:<26} " + " ".join(f"{r[f'codec_{w}_{topic}_us']:8.2f}" for w in ("hand", "rclpy", "rosbags")))
    print(f"  {'per lockstep step':<26} " + " ".join(f"{r[f'codec_{w}_us_per_step']:8.2f}"
                                                  for w in ("hand", "rclpy", "rosbags")))


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(), show)
