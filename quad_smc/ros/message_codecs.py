"""The busy topics as message objects, with the calls of the CDR codecs (:mod:`.cdr_codecs`; ``cdr_codec: false``).

:func:`codecs` gives a node its encoders either way; the decoders of
:mod:`.cdr_codecs` read bytes and message objects alike.
"""
from __future__ import annotations

import copy

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState, Range

from .cdr_codecs import ClockWire, ImuWire, JointStateWire, OdometryWire, PoseStampedWire, RangeWire, TransformWire


def _stamp(msg, sec: int, nanosec: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


def _quat(o, q) -> None:
    o.w, o.x, o.y, o.z = q


class ImuMessage:
    def __init__(self, template: Imu):
        self.msg = copy.deepcopy(template)

    def pack(self, sec: int, nanosec: int, q, w, a) -> Imu:
        m = _stamp(self.msg, sec, nanosec)
        _quat(m.orientation, q)
        v, f = m.angular_velocity, m.linear_acceleration
        (v.x, v.y, v.z), (f.x, f.y, f.z) = w, a
        return m


class JointStateMessage:
    def __init__(self, names, frame_id: str = ""):
        self.msg = JointState(name=list(names), velocity=[0.0] * len(names))
        self.msg.header.frame_id = frame_id

    def pack(self, sec: int, nanosec: int, velocity) -> JointState:
        m = _stamp(self.msg, sec, nanosec)
        m.velocity = [float(v) for v in velocity]
        return m


class OdometryMessage:
    def __init__(self, template: Odometry):
        self.msg = copy.deepcopy(template)

    def pack(self, sec: int, nanosec: int, position, q, velocity, rates) -> Odometry:
        m = _stamp(self.msg, sec, nanosec)
        p, t = m.pose.pose.position, m.twist.twist
        p.x, p.y, p.z = position
        _quat(m.pose.pose.orientation, q)
        (t.linear.x, t.linear.y, t.linear.z), (t.angular.x, t.angular.y, t.angular.z) = velocity, rates
        return m


class PoseStampedMessage:
    def __init__(self, frame_id: str):
        self.msg = PoseStamped()
        self.msg.header.frame_id = frame_id

    def pack(self, sec: int, nanosec: int, position, q) -> PoseStamped:
        m = _stamp(self.msg, sec, nanosec)
        p = m.pose.position
        p.x, p.y, p.z = position
        _quat(m.pose.orientation, q)
        return m


class RangeMessage:
    def __init__(self, template: Range):
        self.template = copy.deepcopy(template)

    def pack(self, sec: int, nanosec: int, distance: float) -> Range:
        # A new message each time: a delayed sample and the current one may go out together.
        m = copy.deepcopy(self.template)
        m.range = float(distance)
        return _stamp(m, sec, nanosec)


class ClockMessage:
    def __init__(self):
        from rosgraph_msgs.msg import Clock
        self.msg = Clock()

    def pack(self, sec: int, nanosec: int):
        self.msg.clock.sec, self.msg.clock.nanosec = sec, nanosec
        return self.msg


class TransformMessage:
    def __init__(self, template):
        self.msg = copy.deepcopy(template)

    def pack(self, sec: int, nanosec: int, position, q):
        tf = _stamp(self.msg.transforms[0], sec, nanosec).transform
        t, r = tf.translation, tf.rotation
        t.x, t.y, t.z = position
        _quat(r, q)
        return self.msg


def codecs(cdr: bool) -> dict:
    """The encoders a node uses, as CDR bytes (``cdr``) or as message objects; subscribe with ``raw=cdr``."""
    if cdr:
        return {"imu": ImuWire, "joint_state": JointStateWire, "odometry": OdometryWire, "pose": PoseStampedWire,
                "range": RangeWire, "clock": ClockWire, "transform": TransformWire}
    return {"imu": ImuMessage, "joint_state": JointStateMessage, "odometry": OdometryMessage,
            "pose": PoseStampedMessage, "range": RangeMessage, "clock": ClockMessage, "transform": TransformMessage}
