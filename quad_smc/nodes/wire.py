"""The busy topics on the wire: CDR bytes packed and unpacked without message objects.

At 500 Hz most of a node's work is rclpy building and converting Python
message objects (an Imu is a header, three vectors and three covariance
arrays). The nodes take their busy topics (IMU, command, odometry, setpoint)
with ``raw=True`` and publish bytes, through the codecs here. The types on the
wire are unchanged, so every other ROS node sees ordinary messages.

CDR (XCDR1, what rmw_fastrtps and rmw_cyclonedds send for these types): a
4-byte encapsulation header (``00 01`` little-endian, ``00 00`` big-endian),
then the fields, each aligned to its size counted from the end of that header.
Bytes in another encapsulation are decoded by rclpy instead: slower, never
wrong.

Encoding uses a :class:`Template`: the message serialized by rclpy once, the
offsets of the fields that change learnt from rclpy's own output (serialized
with the field at +1.5 and at -1.5) rather than computed here.

With a node's ``cdr_codec`` parameter false the nodes publish and take
ordinary message objects instead (:mod:`.message_codec` has the same calls),
and each ``decode_*`` here also takes a message object. BENCHMARKS.md has
what the bytes buy.
"""
from __future__ import annotations

import copy
import struct

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState

_ENDIAN = {b"\x00\x01": "<", b"\x00\x00": ">"}
_PLUS, _MINUS = struct.pack("<d", 1.5), struct.pack("<d", -1.5)


def _align(pos: int, size: int) -> int:
    """Next offset aligned to ``size``, counted from the end of the encapsulation header."""
    return 4 + (-(-(pos - 4) // size) * size)


def _skip_string(buf, pos: int, e: str) -> int:
    pos = _align(pos, 4)
    (n,) = struct.unpack_from(e + "I", buf, pos)
    return pos + 4 + n


def _head(buf, strings: int):
    """(endianness, sec, nanosec, offset of the first double after the header and ``strings - 1`` more strings).

    None for an encapsulation this module does not read, or a message object.
    """
    if not isinstance(buf, (bytes, bytearray, memoryview)):
        return None
    e = _ENDIAN.get(bytes(buf[:2]))
    if e is None:
        return None
    sec, nanosec = struct.unpack_from(e + "iI", buf, 4)
    pos = 12
    for _ in range(strings):
        pos = _skip_string(buf, pos, e)
    return e, sec, nanosec, _align(pos, 8)


def _message(buf, msg_type):
    """A message object as it is; bytes in an encapsulation this module does not read, through rclpy."""
    return buf if isinstance(buf, msg_type) else deserialize_message(bytes(buf), msg_type)


def _set(msg, path: str, value: float):
    """``msg`` with the double at ``path`` (or the first element of the sequence there) set to ``value``."""
    *parents, name = path.split(".")
    obj = msg
    for p in parents:
        obj = getattr(obj, p)
    if isinstance(getattr(obj, name), float):
        setattr(obj, name, value)
    else:
        setattr(obj, name, [value] + list(getattr(obj, name))[1:])
    return msg


def _exact(raw: bytes, msg_type) -> bytes:
    """``raw`` without trailing bytes past the message.

    rclpy's ``serialize_message`` sizes its buffer by an estimate and may return a few bytes more
    than the message (a JointState comes back 4 bytes long); the middleware ignores them, strict
    readers (rosbags) refuse them. The shortest prefix that still deserializes to the same message
    is the message.
    """
    whole = deserialize_message(raw, msg_type)
    n = len(raw)
    while n > 4:
        try:
            if deserialize_message(raw[:n - 1], msg_type) != whole:
                break
        except Exception:  # noqa: BLE001 - too short: the serializer says so with its own exception
            break
        n -= 1
    return raw[:n]


class Template:
    """A message serialized once, with the places of its changing double fields learnt.

    ``paths`` name the first double of each group that :meth:`pack` fills (``"orientation.x"``; a
    sequence field such as ``"velocity"`` means its first element, and must not be empty).
    """

    def __init__(self, msg, paths: list[str]):
        msg = copy.deepcopy(msg)
        self.offsets = []
        for path in paths:
            # Serialized with the field at +1.5 and at -1.5, the two differ where that double is (and
            # maybe in padding bytes, which the serializer does not clear): whatever else it holds.
            plus, minus = (serialize_message(_set(msg, path, v)) for v in (1.5, -1.5))
            at = [i for i in range(4, len(plus) - 7, 4)
                  if plus[i:i + 8] == _PLUS and minus[i:i + 8] == _MINUS]
            if plus[:2] != b"\x00\x01" or len(at) != 1:
                raise ValueError(f"cannot place field {path!r} in the little-endian CDR of "
                                 f"{type(msg).__name__}")
            self.offsets.append(at[0])
        self.buf = bytearray(_exact(serialize_message(msg), type(msg)))

    def pack(self, sec: int, nanosec: int, *groups) -> bytes:
        """Bytes with this stamp and each group of doubles (wire order) at its place."""
        buf = self.buf
        struct.pack_into("<iI", buf, 4, sec, nanosec)
        for at, values in zip(self.offsets, groups):
            struct.pack_into("<%dd" % len(values), buf, at, *values)
        return bytes(buf)


# ---------------------------------------------------------------- sensor_msgs/Imu

class ImuWire(Template):
    """Imu bytes from one template (frame, covariances) and each sample."""

    def __init__(self, template: Imu):
        super().__init__(template, ["orientation.x", "angular_velocity.x", "linear_acceleration.x"])

    def pack(self, sec: int, nanosec: int, q, w, a) -> bytes:   # noqa: D102 - q is (w, x, y, z)
        return super().pack(sec, nanosec, (q[1], q[2], q[3], q[0]), w, a)


def decode_imu(buf):
    """(sec, nanosec, (w, x, y, z), (wx, wy, wz), (ax, ay, az)) of Imu bytes."""
    head = _head(buf, 1)
    if head is None:
        m = _message(buf, Imu)
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        return (m.header.stamp.sec, m.header.stamp.nanosec, (o.w, o.x, o.y, o.z), (w.x, w.y, w.z),
                (a.x, a.y, a.z))
    e, sec, nanosec, pos = head          # then 37 doubles: orientation, cov[9], rates, cov[9], force, cov[9]
    x, y, z, w = struct.unpack_from(e + "4d", buf, pos)
    return (sec, nanosec, (w, x, y, z), struct.unpack_from(e + "3d", buf, pos + 104),
            struct.unpack_from(e + "3d", buf, pos + 200))


# ---------------------------------------------------------------- sensor_msgs/JointState

class JointStateWire(Template):
    """JointState bytes of fixed names, one velocity per name."""

    def __init__(self, names, frame_id: str = ""):
        msg = JointState(name=list(names), velocity=[0.0] * len(names))
        msg.header.frame_id = frame_id
        super().__init__(msg, ["velocity"])

    def pack(self, sec: int, nanosec: int, velocity) -> bytes:  # noqa: D102
        return super().pack(sec, nanosec, velocity)


def decode_joint_state(buf):
    """(sec, nanosec, names, position, velocity, effort) of JointState bytes."""
    e = _ENDIAN.get(bytes(buf[:2])) if isinstance(buf, (bytes, bytearray, memoryview)) else None
    if e is None:
        m = _message(buf, JointState)
        return (m.header.stamp.sec, m.header.stamp.nanosec, list(m.name), list(m.position), list(m.velocity),
                list(m.effort))
    sec, nanosec = struct.unpack_from(e + "iI", buf, 4)
    pos = _align(_skip_string(buf, 12, e), 4)
    (count,) = struct.unpack_from(e + "I", buf, pos)
    pos += 4
    names = []
    for _ in range(count):
        pos = _align(pos, 4)
        (n,) = struct.unpack_from(e + "I", buf, pos)
        names.append(bytes(buf[pos + 4:pos + 3 + n]).decode())      # n counts the terminating NUL
        pos += 4 + n
    arrays = []
    for _ in range(3):                                             # position, velocity, effort
        pos = _align(pos, 4)
        (n,) = struct.unpack_from(e + "I", buf, pos)
        pos = _align(pos + 4, 8) if n else pos + 4
        arrays.append(list(struct.unpack_from(f"{e}{n}d", buf, pos)))
        pos += 8 * n
    return (sec, nanosec, names, *arrays)


# ---------------------------------------------------------------- nav_msgs/Odometry

class OdometryWire(Template):
    """Odometry bytes from one template (frames, covariances) and each sample."""

    def __init__(self, template: Odometry):
        super().__init__(template, ["pose.pose.position.x", "twist.twist.linear.x"])

    def pack(self, sec: int, nanosec: int, position, q, velocity, rates) -> bytes:  # noqa: D102 - q (w, x, y, z)
        return super().pack(sec, nanosec, (*position, q[1], q[2], q[3], q[0]), (*velocity, *rates))


def decode_odometry(buf):
    """(sec, nanosec, position, (w, x, y, z), body linear velocity, body rates) of Odometry bytes."""
    head = _head(buf, 2)                 # header.frame_id, child_frame_id
    if head is None:
        m = _message(buf, Odometry)
        p, o = m.pose.pose.position, m.pose.pose.orientation
        v, r = m.twist.twist.linear, m.twist.twist.angular
        return (m.header.stamp.sec, m.header.stamp.nanosec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z),
                (v.x, v.y, v.z), (r.x, r.y, r.z))
    e, sec, nanosec, pos = head          # then pose (7), cov[36], twist (6), cov[36]
    px, py, pz, x, y, z, w = struct.unpack_from(e + "7d", buf, pos)
    twist = struct.unpack_from(e + "6d", buf, pos + 43 * 8)
    return sec, nanosec, (px, py, pz), (w, x, y, z), twist[:3], twist[3:]


# ---------------------------------------------------------------- geometry_msgs/PoseStamped

class PoseStampedWire(Template):
    def __init__(self, frame_id: str):
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        super().__init__(msg, ["pose.position.x"])

    def pack(self, sec: int, nanosec: int, position, q) -> bytes:  # noqa: D102 - q (w, x, y, z)
        return super().pack(sec, nanosec, (*position, q[1], q[2], q[3], q[0]))


def decode_pose_stamped(buf):
    """(sec, nanosec, position, (w, x, y, z)) of PoseStamped bytes."""
    head = _head(buf, 1)
    if head is None:
        m = _message(buf, PoseStamped)
        p, o = m.pose.position, m.pose.orientation
        return m.header.stamp.sec, m.header.stamp.nanosec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)
    e, sec, nanosec, pos = head
    px, py, pz, x, y, z, w = struct.unpack_from(e + "7d", buf, pos)
    return sec, nanosec, (px, py, pz), (w, x, y, z)

