"""The busy topics on the wire: CDR bytes packed and unpacked without message objects.

At 500 Hz most of a node's work would be rclpy building and converting Python
message objects (an Imu is a header, three vectors and three covariance
arrays). The nodes take their busy topics (IMU, command, odometry, setpoint,
sonar, lockstep's ``input_ack``) with ``raw=True`` and publish bytes (those and motor speeds, ``/tf``,
``/clock``) through the codecs here, on the layout rules of :mod:`.cdr`. The
types on the wire are unchanged, so every other ROS node sees ordinary
messages. Bytes in an encapsulation this module does not read are decoded by
rclpy instead: slower, never wrong.

Each decoder remembers the layouts it has read (the frame's and the names'
lengths fix where every field lies): a stream of one layout is read with one
precompiled ``struct`` call, and a message of another layout is worked out
anew.

With a node's ``cdr_codec`` parameter false the nodes publish and take
ordinary message objects instead (:mod:`.message_codecs` has the same calls),
and each decoder here also takes a message object. BENCHMARKS.md has what the
bytes buy.
"""
from __future__ import annotations

import functools
import struct

import numpy as np
from numba import njit

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import Header

from quad_sim.runtime import ROTOR_NAMES, parse_command

from .cdr import COUNT, STAMP, Template, align, endianness, skip_string


def _message(buf, msg_type):
    """A message object as it is; bytes in an encapsulation this module does not read, through rclpy."""
    return buf if isinstance(buf, msg_type) else deserialize_message(bytes(buf), msg_type)


@functools.lru_cache(maxsize=64)
def _after_strings(e: str, fmt: str, lengths: tuple) -> struct.Struct:
    """One ``struct`` for a message that is a stamp, then strings of ``lengths`` (their CDR counts), then
    the doubles of ``fmt`` from the first offset aligned to 8 after them (``fmt`` spells its own gaps)."""
    pos = 12
    for n in lengths:
        pos = align(pos, 4) + 4 + n
    return struct.Struct(f"{e}4xiI{align(pos, 8) - 12}x{fmt}")


def _string_lengths(buf, e: str, count: int) -> tuple:
    """The CDR counts of the ``count`` strings after the stamp."""
    lengths, pos = [], 12
    for _ in range(count):
        pos = align(pos, 4)
        n = COUNT[e].unpack_from(buf, pos)[0]
        lengths.append(n)
        pos += 4 + n
    return tuple(lengths)


# ---------------------------------------------------------------- sensor_msgs/Imu

class ImuWire(Template):
    """Imu bytes from one template (frame, covariances) and each sample."""

    def __init__(self, template: Imu):
        super().__init__(template, [("orientation.x", 4), ("angular_velocity.x", 3), ("linear_acceleration.x", 3)])

    def pack(self, sec: int, nanosec: int, q, w, a) -> bytes:   # noqa: D102 - q is (w, x, y, z)
        return super().pack(sec, nanosec, (q[1], q[2], q[3], q[0]), w, a)


def decode_imu(buf):
    """(sec, nanosec, (w, x, y, z), (wx, wy, wz), (ax, ay, az)) of Imu bytes (or an Imu)."""
    e = endianness(buf)
    if e is None:
        m = _message(buf, Imu)
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        return (m.header.stamp.sec, m.header.stamp.nanosec, (o.w, o.x, o.y, o.z), (w.x, w.y, w.z),
                (a.x, a.y, a.z))
    # After the frame: orientation, cov[9], rates, cov[9], force, cov[9] (doubles).
    layout = _after_strings(e, "4d72x3d72x3d", (COUNT[e].unpack_from(buf, 12)[0],))
    sec, nanosec, x, y, z, w, *rest = layout.unpack_from(buf)
    return sec, nanosec, (w, x, y, z), tuple(rest[:3]), tuple(rest[3:])


def decode_imu_into(buf, sample) -> tuple[int, int]:
    """:func:`decode_imu` into ``sample`` (11,): ``w`` then the wire's order (x, y, z, w, the rates, the
    specific force), so that ``sample[:4]`` is (w, x, y, z), ``sample[5:8]`` the rates and ``sample[8:]``
    the force; (sec, nanosec). Little-endian bytes in one compiled call (a third of the ``struct`` call and
    copies, which read the rest)."""
    if type(buf) is bytes:
        read, sec, nanosec = _imu_little_endian(buf, sample)
        if read:
            return sec, nanosec
    e = endianness(buf)
    if e is None:
        sec, nanosec, (qw, qx, qy, qz), w, a = decode_imu(buf)
        sample[:] = (qw, qx, qy, qz, qw, *w, *a)
        return sec, nanosec
    values = _after_strings(e, "4d72x3d72x3d", (COUNT[e].unpack_from(buf, 12)[0],)).unpack_from(buf)
    sample[1:] = values[2:]
    sample[0] = values[5]
    return values[0], values[1]


def warm_up() -> None:
    """Compile (or load from numba's cache) the compiled decoders, so that the first sample does not wait."""
    decode_imu_into(serialize_message(Imu()), np.zeros(11))
    decode_odometry_into(serialize_message(Odometry()), np.zeros(14))
    reader, command = CommandReader(1.0), JointStateWire(ROTOR_NAMES).pack(0, 0, (0.0,) * 4)
    for _ in range(2):                  # the layout learned, then read compiled
        reader(command, np.zeros(4))


@njit(cache=True, inline="always")
def _uint32(buf, at):
    return (np.int64(buf[at]) | (np.int64(buf[at + 1]) << 8) | (np.int64(buf[at + 2]) << 16)
            | (np.int64(buf[at + 3]) << 24))


@njit(cache=True)
def _imu_little_endian(buf, sample):
    """:func:`decode_imu_into` of little-endian CDR bytes, the doubles' bytes copied as they are (the
    numbers ``struct`` reads); (False, 0, 0) for bytes of another encapsulation, or too short."""
    size = len(buf)
    if size < 16 or buf[0] != 0 or buf[1] != 1:
        return False, np.int64(0), np.int64(0)
    at = 4 + (12 + _uint32(buf, 12) + 7) // 8 * 8   # the orientation, after the frame (its count has the NUL)
    if size < at + 224:                          # 4 + 9 + 3 + 9 + 3 doubles: to the force's end
        return False, np.int64(0), np.int64(0)
    out = sample.view(np.uint8)
    for i in range(32):                          # orientation x, y, z, w; w again first
        out[8 + i] = buf[at + i]
    for i in range(8):
        out[i] = buf[at + 24 + i]
    for i in range(24):                          # the rates after the orientation's covariance, the force after theirs
        out[40 + i] = buf[at + 104 + i]
        out[64 + i] = buf[at + 200 + i]
    sec = _uint32(buf, 4)
    return True, sec - ((sec >> 31) << 32), _uint32(buf, 8)      # sec is an int32


# ---------------------------------------------------------------- sensor_msgs/JointState

class JointStateWire(Template):
    """JointState bytes of fixed names, one velocity per name."""

    def __init__(self, names, frame_id: str = ""):
        msg = JointState(name=list(names), velocity=[0.0] * len(names))
        msg.header.frame_id = frame_id
        super().__init__(msg, [("velocity", len(names))])

    def pack(self, sec: int, nanosec: int, velocity) -> bytes:  # noqa: D102
        return self.pack_one(sec, nanosec, *velocity)


class JointStateDecoder:
    """(sec, nanosec, names, position, velocity, effort) of JointState bytes (or a JointState).

    The names are read once per layout: the next message is of the same layout when its encapsulation,
    frame, names and the three sequence lengths are byte for byte those of the last one; it is then read
    with one ``struct`` call (stamp and the three arrays).
    """

    def __init__(self):
        # (encapsulation bytes, end of the frame and names, their bytes, (offset, bytes) of the 2nd and 3rd
        # lengths, names, struct of stamp and arrays, where each array ends in its values)
        self._last = None

    def __call__(self, buf):
        last = self._last
        if (last is not None and type(buf) is bytes and buf[:2] == last[0] and buf[12:last[1]] == last[2]
                and buf[last[3]:last[3] + 4] == last[4] and buf[last[5]:last[5] + 4] == last[6]):
            values, (p, v, f) = last[8].unpack_from(buf, 4), last[9]
            return values[0], values[1], list(last[7]), list(values[2:p]), list(values[p:v]), list(values[v:f])
        e = endianness(buf)
        if e is None:
            m = _message(buf, JointState)
            return (m.header.stamp.sec, m.header.stamp.nanosec, list(m.name), list(m.position), list(m.velocity),
                    list(m.effort))
        names, arrays = self._layout(buf, e)
        sec, nanosec = STAMP[e].unpack_from(buf, 4)
        return (sec, nanosec, list(names), *(list(st.unpack_from(buf, at)) for at, st in arrays))

    def _layout(self, buf, e: str):
        pos = align(skip_string(buf, 12, e), 4)
        (count,) = COUNT[e].unpack_from(buf, pos)
        pos += 4
        names = []
        for _ in range(count):
            pos = align(pos, 4)
            (n,) = COUNT[e].unpack_from(buf, pos)
            names.append(bytes(buf[pos + 4:pos + 3 + n]).decode())      # n counts the terminating NUL
            pos += 4 + n
        arrays, lengths = [], []
        for _ in range(3):                                              # position, velocity, effort
            pos = align(pos, 4)
            (n,) = COUNT[e].unpack_from(buf, pos)
            lengths.append((pos, bytes(buf[pos:pos + 4])))
            pos = align(pos + 4, 8) if n else pos + 4
            arrays.append((pos, struct.Struct(f"{e}{n}d")))
            pos += 8 * n
        # The whole message from the stamp on in one struct: the stamp, then each array after its gap.
        counts = [st.size // 8 for _, st in arrays]
        fmt, at = f"{e}iI", 12
        for (offset, _), count in zip(arrays, counts):
            if count:
                fmt, at = fmt + f"{offset - at}x{count}d", offset + 8 * count
        ends = tuple(2 + sum(counts[:i + 1]) for i in range(3))
        (first, first_bytes), (second, second_bytes) = lengths[1:]
        self._last = (bytes(buf[:2]), lengths[0][0] + 4, bytes(buf[12:lengths[0][0] + 4]), first, first_bytes,
                      second, second_bytes, tuple(names), struct.Struct(fmt), ends)
        return tuple(names), tuple(arrays)


decode_joint_state = JointStateDecoder()


class CommandReader:
    """A rotor-speed command (JointState bytes, or a message) into a vehicle's command row, as
    :func:`quad_sim.runtime.parse_command` takes it: four finite speeds >= 0 [rad/s] named rotor_1..4 (any
    order) or unnamed, capped at ``top``.

    A command of the layout of the last one taken with its names in rotor order (a controller's stream) is
    read, checked and written in one compiled call; any other goes through :class:`JointStateDecoder` and
    ``parse_command``, and teaches the reader its layout.
    """

    def __init__(self, top: float):
        self.top = top
        self.decode = JointStateDecoder()
        # The layout: bytes 12 up to the speeds (frame, names, the counts) and after them (effort's count).
        self._head = self._tail = None
        self._speeds = np.zeros(4)                  # the compiled call's speeds, before they are checked

    def __call__(self, buf, row: np.ndarray) -> int | None:
        """The command's stamp [ns], its speeds written into ``row`` (4,); None when it is refused (``row`` as it
        was)."""
        if self._head is not None and type(buf) is bytes:
            read, sec, nanosec = _speeds_little_endian(buf, self._head, self._tail, self._speeds, self.top, row)
            if read:
                return sec * 1_000_000_000 + nanosec if read > 0 else None
        sec, nanosec, names, position, velocity, effort = self.decode(buf)
        speeds = parse_command(names, velocity, self.top)
        if speeds is None:
            return None
        row[0], row[1], row[2], row[3] = speeds
        if (type(buf) is bytes and buf[:2] == b"\x00\x01" and tuple(names) in ((), ROTOR_NAMES) and not position
                and not effort):
            at = self.decode._layout(buf, "<")[1][1][0]      # where the speeds lie (velocity's values)
            self._head = np.frombuffer(buf[12:at], np.uint8).copy()
            self._tail = np.frombuffer(buf[at + 32:], np.uint8).copy()
        return sec * 1_000_000_000 + nanosec


@njit(cache=True)
def _speeds_little_endian(buf, head, tail, speeds, top, row):
    """:class:`CommandReader` of little-endian bytes of its layout: (1, sec, nanosec) with the speeds in
    ``row``, (-1, ...) for speeds refused (``row`` unchanged), (0, ...) for bytes of another layout."""
    at = 12 + head.size
    if len(buf) != at + 32 + tail.size or buf[0] != 0 or buf[1] != 1:
        return 0, np.int64(0), np.int64(0)
    for i in range(head.size):
        if buf[12 + i] != head[i]:
            return 0, np.int64(0), np.int64(0)
    for i in range(tail.size):
        if buf[at + 32 + i] != tail[i]:
            return 0, np.int64(0), np.int64(0)
    out = speeds.view(np.uint8)
    for i in range(32):
        out[i] = buf[at + i]
    sec = _uint32(buf, 4)
    sec, nanosec = sec - ((sec >> 31) << 32), _uint32(buf, 8)      # sec is an int32
    for j in range(4):
        if not (0.0 <= speeds[j] < np.inf):                          # NaN fails too
            return -1, sec, nanosec
    for j in range(4):
        row[j] = min(speeds[j], top)
    return 1, sec, nanosec


# ---------------------------------------------------------------- nav_msgs/Odometry

class OdometryWire(Template):
    """Odometry bytes from one template (frames, covariances) and each sample."""

    def __init__(self, template: Odometry):
        super().__init__(template, [("pose.pose.position.x", 7), ("twist.twist.linear.x", 6)])

    def pack(self, sec: int, nanosec: int, position, q, velocity, rates) -> bytes:  # noqa: D102 - q (w, x, y, z)
        return super().pack(sec, nanosec, (*position, q[1], q[2], q[3], q[0]), (*velocity, *rates))


def decode_odometry(buf):
    """(sec, nanosec, position, (w, x, y, z), body linear velocity, body rates) of Odometry bytes."""
    layout = _odometry_layout.get(buf)          # bytes of the last layout: read at once
    if layout is None:
        e = endianness(buf)
        if e is None:
            m = _message(buf, Odometry)
            p, o = m.pose.pose.position, m.pose.pose.orientation
            v, r = m.twist.twist.linear, m.twist.twist.angular
            return (m.header.stamp.sec, m.header.stamp.nanosec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z),
                    (v.x, v.y, v.z), (r.x, r.y, r.z))
        # After header.frame_id and child_frame_id: pose (7 doubles), cov[36], twist (6), cov[36].
        lengths = _string_lengths(buf, e, 2)
        layout = _odometry_layout.keep(buf, lengths, _after_strings(e, "7d288x6d", lengths))
    sec, nanosec, px, py, pz, x, y, z, w, *twist = layout.unpack_from(buf)
    return sec, nanosec, (px, py, pz), (w, x, y, z), tuple(twist[:3]), tuple(twist[3:])


def decode_odometry_into(buf, sample) -> tuple[int, int]:
    """:func:`decode_odometry` into ``sample`` (14,): the position, ``w``, then the orientation in the wire's
    order (x, y, z, w), the body linear velocity and rates, so that ``sample[:3]`` is the position,
    ``sample[3:7]`` (w, x, y, z), ``sample[8:11]`` the velocity and ``sample[11:]`` the rates; (sec,
    nanosec). Little-endian bytes in one compiled call, as the IMU (:func:`decode_imu_into`)."""
    if type(buf) is bytes:
        read, sec, nanosec = _odometry_little_endian(buf, sample)
        if read:
            return sec, nanosec
    sec, nanosec, position, (w, x, y, z), velocity, rates = decode_odometry(buf)
    sample[:] = (*position, w, x, y, z, w, *velocity, *rates)
    return sec, nanosec


@njit(cache=True)
def _odometry_little_endian(buf, sample):
    """:func:`decode_odometry_into` of little-endian CDR bytes, the doubles' bytes copied as they are; (False,
    0, 0) for bytes of another encapsulation, or too short."""
    size = len(buf)
    if size < 16 or buf[0] != 0 or buf[1] != 1:
        return False, np.int64(0), np.int64(0)
    child = (12 + _uint32(buf, 12) + 3) // 4 * 4          # child_frame_id's count, after the frame [from 4]
    if size < 4 + child + 4:
        return False, np.int64(0), np.int64(0)
    at = 4 + (child + 4 + _uint32(buf, 4 + child) + 7) // 8 * 8     # the pose, after the child frame
    if size < at + 392:                          # pose (7 doubles), its covariance (36), the twist (6)
        return False, np.int64(0), np.int64(0)
    out = sample.view(np.uint8)
    for i in range(56):                          # the position, the orientation x, y, z, w
        out[i + 8 if i >= 24 else i] = buf[at + i]
    for i in range(8):                           # w again, before x
        out[24 + i] = buf[at + 48 + i]
    for i in range(48):                          # the twist, after the pose's covariance
        out[64 + i] = buf[at + 344 + i]
    sec = _uint32(buf, 4)
    return True, sec - ((sec >> 31) << 32), _uint32(buf, 8)      # sec is an int32


class _LastLayout:
    """A decoder's last layout: a message whose encapsulation and strings (after the stamp) are byte for byte
    those of the last one is read with the last one's ``struct``, the strings' lengths not read again. Kept
    as one tuple, replaced whole: a reader on another thread sees one layout or the other, never a mix."""

    def __init__(self):
        self._last = (b"", 0, b"", None)        # encapsulation, end of the strings, their bytes, the struct

    def get(self, buf) -> struct.Struct | None:
        encapsulation, end, strings, layout = self._last
        if type(buf) is bytes and buf[:2] == encapsulation and buf[12:end] == strings:
            return layout
        return None

    def keep(self, buf, lengths: tuple, layout: struct.Struct) -> struct.Struct:
        """``layout`` for messages whose strings after the stamp have these CDR ``lengths``, as ``buf``'s."""
        end = 12
        for n in lengths:
            end = align(end, 4) + 4 + n
        self._last = (bytes(buf[:2]), end, bytes(buf[12:end]), layout)
        return layout


_odometry_layout = _LastLayout()


# ---------------------------------------------------------------- geometry_msgs/PoseStamped

class PoseStampedWire(Template):
    def __init__(self, frame_id: str):
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        super().__init__(msg, [("pose.position.x", 7)])

    def pack(self, sec: int, nanosec: int, position, q) -> bytes:  # noqa: D102 - q (w, x, y, z)
        return self.pack_one(sec, nanosec, *position, q[1], q[2], q[3], q[0])


def decode_pose_stamped(buf):
    """(sec, nanosec, position, (w, x, y, z)) of PoseStamped bytes."""
    e = endianness(buf)
    if e is None:
        m = _message(buf, PoseStamped)
        p, o = m.pose.position, m.pose.orientation
        return m.header.stamp.sec, m.header.stamp.nanosec, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)
    layout = _after_strings(e, "7d", (COUNT[e].unpack_from(buf, 12)[0],))
    sec, nanosec, px, py, pz, x, y, z, w = layout.unpack_from(buf)
    return sec, nanosec, (px, py, pz), (w, x, y, z)


# ---------------------------------------------------------------- sensor_msgs/Range

class RangeWire(Template):
    """Range bytes from one template (frame, radiation type, field of view, limits) and each reading."""

    def __init__(self, template: Range):
        super().__init__(template, [("range", 1, "f")])

    def pack(self, sec: int, nanosec: int, distance: float) -> bytes:  # noqa: D102
        return self.pack_one(sec, nanosec, distance)


def decode_range(buf):
    """(sec, nanosec, range) of Range bytes (float32 range, as a Range's ``range`` reads)."""
    e = endianness(buf)
    if e is None:
        m = _message(buf, Range)
        return m.header.stamp.sec, m.header.stamp.nanosec, m.range
    sec, nanosec, distance = _range_layout(e, COUNT[e].unpack_from(buf, 12)[0]).unpack_from(buf)
    return sec, nanosec, distance


@functools.lru_cache(maxsize=64)
def _range_layout(e: str, frame_count: int) -> struct.Struct:
    """After the frame: radiation_type (uint8), then field_of_view, min_range, max_range, range (float32)."""
    range_at = align(16 + frame_count + 1, 4) + 12
    return struct.Struct(f"{e}4xiI{range_at - 12}xf")


# ---------------------------------------------------------------- std_msgs/Header (lockstep's input_ack)

def decode_header(buf) -> tuple[int, int, str]:
    """(sec, nanosec, frame_id) of Header bytes (or a Header)."""
    e = endianness(buf)
    if e is None:
        m = _message(buf, Header)
        return m.stamp.sec, m.stamp.nanosec, m.frame_id
    sec, nanosec, count = _HEADER[e].unpack_from(buf, 4)
    return sec, nanosec, bytes(buf[16:15 + count]).decode()     # the count takes in the terminating NUL


_HEADER = {e: struct.Struct(f"{e}iII") for e in "<>"}     # the stamp, then the frame's length


# ---------------------------------------------------------------- rosgraph_msgs/Clock, tf2_msgs/TFMessage

class ClockWire(Template):
    def __init__(self):
        from rosgraph_msgs.msg import Clock
        super().__init__(Clock(), [], stamp="clock")


class TransformWire(Template):
    """A TFMessage of one transform (frames from ``template``): its stamp, translation and rotation."""

    def __init__(self, template):
        super().__init__(template, [("transforms[0].transform.translation.x", 7)], stamp="transforms[0].header.stamp")

    def pack(self, sec: int, nanosec: int, position, q) -> bytes:  # noqa: D102 - q (w, x, y, z)
        return self.pack_one(sec, nanosec, *position, q[1], q[2], q[3], q[0])
