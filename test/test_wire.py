"""The CDR codecs of the busy topics agree with rclpy's own serialization, both ways."""
import struct

import numpy as np
import pytest
from conftest import tf2_msgs
from geometry_msgs.msg import PoseStamped  # noqa: E402
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, JointState, Range  # noqa: E402

from quad_smc.ros import cdr_codecs, message_codecs  # noqa: E402

finite = st.floats(-1e9, 1e9)
anything = st.floats(allow_nan=False)          # NaN != NaN would fail the equality, not the codec
frames = st.text(st.characters(codec="ascii", exclude_characters="\x00"), max_size=13)
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))
vec = st.tuples(anything, anything, anything)
quat = st.tuples(anything, anything, anything, anything)
cov9 = st.lists(finite, min_size=9, max_size=9)
cov36 = st.lists(finite, min_size=36, max_size=36)
single = st.floats(width=32, allow_nan=False)     # a float32 field keeps what it is given: only float32 values
pytestmark = pytest.mark.unit

SETTINGS = settings(max_examples=150, deadline=None)


def stamped(msg, stamp, frame):
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame
    return msg


@SETTINGS
@given(stamp=stamps, frame=frames, q=quat, w=vec, a=vec, covs=st.tuples(cov9, cov9, cov9))
def test_imu(stamp, frame, q, w, a, covs):
    m = stamped(Imu(), stamp, frame)
    m.orientation_covariance, m.angular_velocity_covariance, m.linear_acceleration_covariance = covs
    o = m.orientation
    o.w, o.x, o.y, o.z = q
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = a
    assert cdr_codecs.decode_imu(serialize_message(m)) == (*stamp, q, w, a)
    assert deserialize_message(cdr_codecs.ImuWire(m).pack(*stamp, q, w, a), Imu) == m
    # Into the controller's sample: bytes (the compiled path), other bytes-like and the message (the rest)
    want = [q[0], q[1], q[2], q[3], q[0], *w, *a]
    for raw in (serialize_message(m), bytearray(serialize_message(m)), m):
        sample = np.full(11, np.nan)
        assert cdr_codecs.decode_imu_into(raw, sample) == stamp
        assert sample.tolist() == want


names = st.lists(st.text(st.characters(codec="ascii", exclude_characters="\x00"), max_size=9), max_size=5)
doubles = st.lists(anything, max_size=5)


@SETTINGS
@given(stamp=stamps, frame=frames, name=names, position=doubles, velocity=doubles, effort=doubles)
def test_joint_state(stamp, frame, name, position, velocity, effort):
    m = stamped(JointState(name=name, position=position, velocity=velocity, effort=effort), stamp, frame)
    raw = serialize_message(m)
    for _ in range(2):          # the layout read, then the one struct call of a known layout
        assert cdr_codecs.decode_joint_state(raw) == (*stamp, name, position, velocity, effort)
    if name:
        v = [float(i) for i in range(len(name))]
        sent = deserialize_message(cdr_codecs.JointStateWire(name, frame).pack(*stamp, v), JointState)
        assert sent == stamped(JointState(name=name, velocity=v), stamp, frame)


@SETTINGS
@given(stamp=stamps, frame=frames, child=frames, p=vec, q=quat, v=vec, r=vec, covs=st.tuples(cov36, cov36))
def test_odometry(stamp, frame, child, p, q, v, r, covs):
    m = stamped(Odometry(child_frame_id=child), stamp, frame)
    m.pose.covariance, m.twist.covariance = covs
    pp, oo = m.pose.pose.position, m.pose.pose.orientation
    pp.x, pp.y, pp.z = p
    oo.w, oo.x, oo.y, oo.z = q
    tl, ta = m.twist.twist.linear, m.twist.twist.angular
    tl.x, tl.y, tl.z = v
    ta.x, ta.y, ta.z = r
    raw = serialize_message(m)
    for _ in range(2):          # the layout read, then the known one
        assert cdr_codecs.decode_odometry(raw) == (*stamp, p, q, v, r)
    assert deserialize_message(cdr_codecs.OdometryWire(m).pack(*stamp, p, q, v, r), Odometry) == m
    # Into a sample: through the bytes (the compiled path), a bytearray and the message, the same
    samples = np.zeros((3, 14))
    for sample, source in zip(samples, (raw, bytearray(raw), m)):
        assert cdr_codecs.decode_odometry_into(source, sample) == stamp
    assert samples[0].tolist() == samples[1].tolist() == samples[2].tolist()
    assert (samples[0, :3].tolist(), samples[0, 3:7].tolist(), samples[0, 8:11].tolist(),
            samples[0, 11:].tolist()) == (list(p), list(q), list(v), list(r))


@SETTINGS
@given(stamp=stamps, frame=frames, p=vec, q=quat)
def test_pose_stamped(stamp, frame, p, q):
    m = stamped(PoseStamped(), stamp, frame)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    o = m.pose.orientation
    o.w, o.x, o.y, o.z = q
    assert cdr_codecs.decode_pose_stamped(serialize_message(m)) == (*stamp, p, q)
    assert deserialize_message(cdr_codecs.PoseStampedWire(frame).pack(*stamp, p, q), PoseStamped) == m


@SETTINGS
@given(stamp=stamps, frame=frames, kind=st.integers(0, 255), limits=st.tuples(*[single] * 4), distance=single)
def test_range(stamp, frame, kind, limits, distance):
    m = stamped(Range(radiation_type=kind, range=distance), stamp, frame)
    m.field_of_view, m.min_range, m.max_range, m.variance = limits
    assert cdr_codecs.decode_range(serialize_message(m)) == (*stamp, distance)
    assert deserialize_message(cdr_codecs.RangeWire(m).pack(*stamp, distance), Range) == m


@SETTINGS
@given(stamp=stamps, frame=frames)
def test_header(stamp, frame):
    """lockstep's input_ack: a Header's bytes (as rclpy and the controller's acknowledgement write them, and from
    a big-endian host) read as the message reads."""
    import struct

    from std_msgs.msg import Header

    from quad_smc.ros.cdr import Template
    m = Header(frame_id=frame)
    m.stamp.sec, m.stamp.nanosec = stamp
    want = (*stamp, frame)
    assert cdr_codecs.decode_header(serialize_message(m)) == want
    assert cdr_codecs.decode_header(Template(Header(frame_id=frame), [], stamp="stamp").pack(*stamp)) == want
    assert cdr_codecs.decode_header(m) == want
    big = b"\x00\x00\x00\x00" + struct.pack(">iII", *stamp, len(frame) + 1) + frame.encode() + b"\x00"
    assert cdr_codecs.decode_header(big) == want


@SETTINGS
@given(stamp=stamps, frames_=st.tuples(frames, frames), p=vec, q=quat)
def test_clock_and_transform(stamp, frames_, p, q):
    from geometry_msgs.msg import TransformStamped
    from rosgraph_msgs.msg import Clock
    tf2 = tf2_msgs()
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = stamp
    assert deserialize_message(cdr_codecs.ClockWire().pack(*stamp), Clock) == clock
    t = stamped(TransformStamped(child_frame_id=frames_[1]), stamp, frames_[0])
    (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) = p
    r = t.transform.rotation
    r.w, r.x, r.y, r.z = q
    template = tf2.TFMessage(transforms=[stamped(TransformStamped(child_frame_id=frames_[1]), (0, 0), frames_[0])])
    assert deserialize_message(cdr_codecs.TransformWire(template).pack(*stamp, p, q), tf2.TFMessage) == \
        tf2.TFMessage(transforms=[t])


@SETTINGS
@given(st.lists(st.tuples(stamps, frames, names, doubles, doubles, doubles), min_size=2, max_size=6))
def test_a_decoder_reads_a_stream_whose_layout_changes(stream):
    """The decoders keep the last message's layout: each message still reads as it is, whether its frame,
    its names or its sequences' lengths are those of the one before or not."""
    decoder = cdr_codecs.JointStateDecoder()
    for stamp, frame, name, position, velocity, effort in stream + stream[::-1]:
        m = stamped(JointState(name=name, position=position, velocity=velocity, effort=effort), stamp, frame)
        assert decoder(serialize_message(m)) == (*stamp, name, position, velocity, effort)
        imu = stamped(Imu(), stamp, frame)
        imu.orientation.x = float(len(name))
        assert cdr_codecs.decode_imu(serialize_message(imu))[2][1] == float(len(name))


def test_joint_states_of_the_same_length_but_other_sequences_read_apart():
    """Four positions and no velocity, then no position and four velocities: the same bytes up to the
    names and the same total length, another layout."""
    decoder = cdr_codecs.JointStateDecoder()
    names = ["r1", "r2", "r3", "r4"]
    for position, velocity in (([1.0, 2.0, 3.0, 4.0], []), ([], [5.0, 6.0, 7.0, 8.0]), ([1.0, 2.0, 3.0, 4.0], [])):
        raw = serialize_message(JointState(name=names, position=position, velocity=velocity))
        assert decoder(raw)[3:5] == (position, velocity)


speeds = st.one_of(st.floats(0.0, 2000.0), st.sampled_from([-1.0, -0.0, 0.0, 1500.0, float("nan"), float("inf")]))
rotor_names = st.one_of(st.just(["rotor_1", "rotor_2", "rotor_3", "rotor_4"]), st.just([]),
                        st.permutations(["rotor_1", "rotor_2", "rotor_3", "rotor_4"]),
                        st.just(["rotor_1", "rotor_2", "rotor_3", "rotor_5"]))


@SETTINGS
@given(st.lists(st.tuples(stamps, st.sampled_from(["", "base_link", "b"]), rotor_names,
                          st.lists(speeds, min_size=3, max_size=5), st.sampled_from([[], [1.0]]),
                          st.sampled_from(["bytes", "bytearray", "message"])), min_size=1, max_size=8))
def test_the_command_reader_takes_what_parse_command_takes(stream):
    """Each command of a stream (the layout kept, changed, learned again; speeds refused; bytes and
    messages) is written into the row, or refused, as decoding it and parse_command say; a refused one
    leaves the row as it was."""
    from quad_sim.runtime import parse_command
    reader, row = cdr_codecs.CommandReader(1000.0), np.full(4, 7.0)
    for stamp, frame, name, velocity, effort, kind in stream + stream:
        m = stamped(JointState(name=name, velocity=velocity, effort=effort), stamp, frame)
        raw = {"bytes": serialize_message(m), "bytearray": bytearray(serialize_message(m)), "message": m}[kind]
        expected = parse_command(name, velocity, 1000.0)       # effort is not read
        before = row.tolist()
        taken = reader(raw, row)
        if expected is None:
            assert taken is None and row.tolist() == before
        else:
            assert taken == stamp[0] * 1_000_000_000 + stamp[1] and row.tolist() == expected


def test_the_command_reader_reads_the_controller_s_stream_compiled():
    """The controller's commands (JointStateWire) after the first are read in the compiled call: the
    decoder of other layouts is not called."""
    from quad_smc.ros.messages import ROTOR_NAMES
    wire, reader, row = cdr_codecs.JointStateWire(ROTOR_NAMES), cdr_codecs.CommandReader(1000.0), np.zeros(4)
    assert reader(wire.pack(1, 2, (1.0, 2.0, 3.0, 4.0)), row) == 1_000_000_002
    reader.decode = None                      # any call of it would fail
    assert reader(wire.pack(-1, 5, (5.0, 1e6, 0.0, 2.5)), row) == -999_999_995
    assert row.tolist() == [5.0, 1000.0, 0.0, 2.5]
    assert reader(wire.pack(3, 0, (5.0, float("nan"), 0.0, 2.5)), row) is None
    assert row.tolist() == [5.0, 1000.0, 0.0, 2.5]


def test_big_endian_bytes_decode_like_little_endian():
    """CDR from a big-endian host: the same values, through the same fast path."""
    m = stamped(Imu(), (7, 8), "imu")
    m.orientation.w, m.angular_velocity.y, m.linear_acceleration.z = 1.0, -0.5, 9.81
    little = serialize_message(m)
    big = bytearray(b"\x00\x00\x00\x00")
    big += struct_swap(little[4:], [("i", 4), ("I", 4), ("I", 4)], "imu\x00")
    assert cdr_codecs.decode_imu(bytes(big)) == cdr_codecs.decode_imu(little)
    samples = np.zeros((2, 11))
    assert cdr_codecs.decode_imu_into(bytes(big), samples[0]) == cdr_codecs.decode_imu_into(little, samples[1])
    assert samples[0].tolist() == samples[1].tolist() and samples[0, 0] == 1.0


def test_imu_bytes_cut_short_are_read_by_the_struct_path_which_says_so():
    """Ending in the force (its covariance and last number cut off): not read by the compiled path."""
    raw = serialize_message(stamped(Imu(), (7, 8), "imu"))
    sample = np.zeros(11)
    assert cdr_codecs.decode_imu_into(raw[:-72], sample) == (7, 8)      # the covariance is not read
    with pytest.raises(struct.error):
        cdr_codecs.decode_imu_into(raw[:-80], sample)


def struct_swap(body: bytes, head, text: str) -> bytes:
    """Big-endian copy of an Imu body: stamp, frame string, then 37 doubles (aligned to 8)."""
    import struct
    out = bytearray()
    pos = 0
    for fmt, size in head:
        out += struct.pack(">" + fmt, *struct.unpack_from("<" + fmt, body, pos))
        pos += size
    out += text.encode()
    pos += len(text)
    while len(out) % 8:
        out += b"\x00"
        pos += 1
    out += struct.pack(">37d", *struct.unpack_from("<37d", body, pos))
    return bytes(out)


@SETTINGS
@given(stamp=stamps, q=quat, w=vec, a=vec, p=vec, v=vec, r=vec,
       speeds=st.lists(anything, min_size=4, max_size=4))
def test_the_message_codecs_send_what_the_cdr_codecs_send(stamp, q, w, a, p, v, r, speeds):
    """cdr_codec false: the nodes publish message objects; the same messages on the wire as the bytes, and the
    decoders read either."""
    imu, odom = stamped(Imu(), (0, 0), "base_link"), stamped(Odometry(), (0, 0), "odom")
    odom.child_frame_id = "base_link"
    pairs = [((cdr_codecs.ImuWire(imu), message_codecs.ImuMessage(imu)), (q, w, a), Imu, cdr_codecs.decode_imu),
             ((cdr_codecs.OdometryWire(odom), message_codecs.OdometryMessage(odom)), (p, q, v, r), Odometry,
              cdr_codecs.decode_odometry),
             ((cdr_codecs.JointStateWire(["r1", "r2", "r3", "r4"], "base_link"),
               message_codecs.JointStateMessage(["r1", "r2", "r3", "r4"], "base_link")), (speeds,), JointState,
              cdr_codecs.decode_joint_state),
             ((cdr_codecs.PoseStampedWire("odom"), message_codecs.PoseStampedMessage("odom")), (p, q), PoseStamped,
              cdr_codecs.decode_pose_stamped)]
    sonar = stamped(Range(radiation_type=Range.ULTRASOUND, min_range=0.25, max_range=4.0), (0, 0), "sonar_link")
    pairs.append(((cdr_codecs.RangeWire(sonar), message_codecs.RangeMessage(sonar)), (0.5,), Range,
                  cdr_codecs.decode_range))
    for (cdr, message), values, msg_type, decode in pairs:
        raw, msg = cdr.pack(*stamp, *values), message.pack(*stamp, *values)
        assert isinstance(msg, msg_type) and deserialize_message(raw, msg_type) == msg
        assert decode(msg) == decode(raw)
    from rosgraph_msgs.msg import Clock
    assert deserialize_message(cdr_codecs.ClockWire().pack(*stamp), Clock) == message_codecs.ClockMessage().pack(*stamp)
    tf2 = tf2_msgs()
    from geometry_msgs.msg import TransformStamped
    template = tf2.TFMessage(transforms=[stamped(TransformStamped(child_frame_id="base_link"), (0, 0), "odom")])
    raw = cdr_codecs.TransformWire(template).pack(*stamp, p, q)
    assert deserialize_message(raw, tf2.TFMessage) == message_codecs.TransformMessage(template).pack(*stamp, p, q)
    assert set(message_codecs.codecs(True)) == set(message_codecs.codecs(False))


def test_odometry_of_two_layouts_in_turn_read_apart():
    """Two vehicles' odometry (child frames of other lengths) through one decoder in turn: the known layout
    changes with each, and each reads as its own."""
    a, b = Odometry(child_frame_id="a/base_link"), Odometry(child_frame_id="large/base_link")
    a.header.frame_id = b.header.frame_id = "odom"
    a.pose.pose.position.x, b.pose.pose.position.x = 1.0, 2.0
    a.twist.twist.angular.z, b.twist.twist.angular.z = 3.0, 4.0
    raws = [serialize_message(m) for m in (a, b)]
    for raw, x, r in [(raws[0], 1.0, 3.0), (raws[1], 2.0, 4.0)] * 2:
        decoded = cdr_codecs.decode_odometry(raw)
        assert decoded[2][0] == x and decoded[5][2] == r
