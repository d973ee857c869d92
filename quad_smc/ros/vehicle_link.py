"""One simulated vehicle's topics on a simulator node: its samples out, its commands and acknowledgements in.

The fleet's simulator (``fleet_simulator``) holds one :class:`VehicleLink` per vehicle, each under the
vehicle's namespace (``/large/imu/data``, ``/large/command/motor_speed``, ...), the topics and QoS of the
one-vehicle ``simulator``; the node paces them together (``quad_smc.ros.pacing``).
"""
from __future__ import annotations

from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState, Range
from std_msgs.msg import Header

from quad_sim.fused import ODOMETRY, SONAR
from quad_sim.runtime import Sample, SimRuntime

from .cdr_codecs import CommandReader, decode_header
from .lockstep import ACK_QOS, stream_qos
from .message_codecs import codecs
from .messages import ROTOR_NAMES, sensor_templates
from .qos import SENSOR_QOS
from .sample_wire import SampleWire


class VehicleLink:
    """``sim``'s vehicle on ``node`` under ``namespace`` (absolute, e.g. ``/large``); ``frames`` its body, world
    and sonar frame ids; ``inputs`` the lockstep inputs its controller acknowledges (``lockstep_inputs``)."""

    def __init__(self, node, name: str, sim: SimRuntime, namespace: str, frames: tuple[str, str, str],
                 cdr_codec: bool, inputs: tuple[str, ...], tf_wire=None):
        self.node, self.name, self.sim, self.frames = node, name, sim, frames
        ns = namespace.rstrip("/") + "/"
        imu_msg, range_msg, odom_msg = sensor_templates(sim.config, *frames)
        codec = codecs(cdr_codec)
        self.imu_wire, self.odom_wire = codec["imu"](imu_msg), codec["odometry"](odom_msg)
        self.range_wire = codec["range"](range_msg)
        self.motor_wire = codec["joint_state"](ROTOR_NAMES, frames[0])
        self.tf_wire = tf_wire
        c = sim.config
        self.imu_pub = node.create_publisher(Imu, ns + "imu/data", stream_qos(c.imu_rate))
        self.sonar_pub = node.create_publisher(Range, ns + "sonar/range", stream_qos(c.sonar_rate))
        self.odom_pub = node.create_publisher(Odometry, ns + "odom", stream_qos(c.odom_rate))
        self.motor_pub = node.create_publisher(JointState, ns + "motor_speeds", stream_qos(c.odom_rate))
        self.read_command = CommandReader(self.sim.vehicle.rotor_speed_max)
        self.command_sub = node.create_subscription(JointState, ns + "command/motor_speed", self._on_command,
                                                    SENSOR_QOS, raw=cdr_codec)
        # Per lockstep input, the stamps sent and not yet acknowledged by the vehicle's controller.
        self.awaited: dict[str, set[int]] = {topic: set() for topic in inputs}
        if inputs:
            self.ack_sub = node.create_subscription(Header, ns + "input_ack", self._on_ack, ACK_QOS, raw=cdr_codec)
        self.last_command_stamp, self.rejected_commands = -1, 0
        self.awaiting: int | None = None          # the stamp of the IMU sample sent last, None: none this step
        self.on_answer = lambda: None             # called with every command that answers the awaited sample

    @property
    def answered(self) -> bool:
        """The IMU sample of the step (if one went out) has its command."""
        return self.awaiting is None or self.last_command_stamp == self.awaiting

    def _on_command(self, raw) -> None:
        stamp_ns = self.read_command(raw, self.sim.command[0])
        if stamp_ns is None:
            self.rejected_commands += 1
            return
        self.sim.command_written()
        self.last_command_stamp = stamp_ns
        if self.last_command_stamp == self.awaiting:
            self.on_answer()

    def _on_ack(self, raw) -> None:
        sec, nanosec, topic = decode_header(raw)
        awaited = self.awaited.get(topic)
        if awaited is not None:
            awaited.discard(sec * 1_000_000_000 + nanosec)

    def prepare(self, offset: int) -> tuple[list, list, list, object]:
        """The samples due now: (the sonar and IMU messages to send, with their publishers), the odometry and
        motor samples for after the answer, the sonar stamps, and the IMU message (None: none this step)."""
        outbox, after, sonar_stamps, imu, imu_ns = prepare_samples(self, self.sim.samples(), offset)
        self.awaiting = None if imu is None else offset + imu_ns
        return outbox, after, sonar_stamps, imu

    def publish_samples(self, after: list, tf_pub) -> list:
        """Publish odometry (with its /tf) and motor speeds; the (publisher, message) pairs of the odometry."""
        return publish_samples(self, after, tf_pub)


def prepare_samples(owner, samples, offset: int) -> tuple[list, list, list, object, int | None]:
    """``samples`` (a SimRuntime's, due now) through ``owner``'s wires (a simulator's, or a fleet's vehicle
    link), stamped ``offset`` ns later: the sonar and IMU messages to send with their publishers, the
    odometry and motor samples for after the answer ((sec, nanosec, sample)), the sonar stamps [ns], and the
    IMU message with its sample's stamp [ns, without the offset] (None, None: none this step). The last IMU
    sample is the one awaited, a delayed one too: its command acts from this step, as offline."""
    outbox, after, sonar_stamps, imu, imu_ns = [], [], [], None, None
    for sample in samples:
        sec, nanosec = divmod(offset + sample.stamp_ns, 1_000_000_000)
        if sample.sensor == "imu":
            q, w, f = sample.values
            imu, imu_ns = owner.imu_wire.pack(sec, nanosec, q[0].tolist(), w[0].tolist(), f[0].tolist()), \
                sample.stamp_ns
            outbox.append((owner.imu_pub, imu))
        elif sample.sensor == "sonar":
            outbox.append((owner.sonar_pub, owner.range_wire.pack(sec, nanosec, float(sample.values[0]))))
            sonar_stamps.append(offset + sample.stamp_ns)
        else:
            after.append((sec, nanosec, sample))
    return outbox, after, sonar_stamps, imu, imu_ns


def prepare_wire(owner, due: int, offset: int) -> tuple[list, list, list, object, int]:
    """:func:`prepare_samples`' answer for a step whose samples ``due`` (quad_sim.fused bits) the fused sampling
    wrote into ``owner.wire`` (a :class:`.SampleWire`): the odometry and motor samples for after the answer
    carry the wire, whose bytes :func:`publish_samples` sends."""
    wire, t_ns = owner.wire, owner.sim.t_ns
    outbox, after, sonar_stamps = [], [], []
    if due & SONAR:
        outbox.append((owner.sonar_pub, wire.message("range")))
        sonar_stamps.append(offset + t_ns)
    if due & ODOMETRY:
        sec, nanosec = divmod(offset + t_ns, 1_000_000_000)
        after += [(sec, nanosec, Sample("odom", t_ns, wire)), (sec, nanosec, Sample("motors", t_ns, wire))]
    imu = wire.message("imu")
    outbox.append((owner.imu_pub, imu))
    return outbox, after, sonar_stamps, imu, t_ns


def publish_samples(owner, after: list, tf_pub) -> list:
    """The odometry (with its /tf: the sample's pose and stamp) and motor-speed samples of ``after`` through
    ``owner``'s wires and publishers (a simulator's, or a fleet's vehicle link), or as the fused sampling wrote
    them (:func:`prepare_wire`); the odometry's (publisher, message) pairs."""
    odometry = []
    for sec, nanosec, sample in after:
        wire = sample.values if isinstance(sample.values, SampleWire) else None
        if sample.sensor == "odom":
            if wire is None:
                position, q, velocity, rates = (v[0].tolist() for v in sample.values)
                msg = owner.odom_wire.pack(sec, nanosec, position, q, velocity, rates)
            else:
                msg = wire.message("odometry")
            owner.odom_pub.publish(msg)
            odometry.append((owner.odom_pub, msg))
            if tf_pub is not None and owner.tf_wire is not None:
                tf_pub.publish(owner.tf_wire.pack(sec, nanosec, position, q) if wire is None
                               else wire.message("transform"))
        elif sample.sensor == "motors":
            owner.motor_pub.publish(owner.motor_wire.pack(sec, nanosec, sample.values[0].tolist()) if wire is None
                                    else wire.message("motors"))
    return odometry
