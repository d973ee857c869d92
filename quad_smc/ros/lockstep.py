"""A lockstep step's ROS side: each input the controller takes, acknowledged; the streams' QoS; the table.

A lockstep simulator sends a step's sonar sample and odometry (the tracker
answers that with a setpoint) before the step's IMU sample, and sends the IMU
sample only once the controller has acknowledged them on ``input_ack``
(std_msgs/Header: ``frame_id`` the input's topic, ``stamp`` its stamp). So the
controller takes the same inputs before each IMU sample as the offline run
does, however the host schedules the processes (docs/architecture.md). In a
step without an IMU sample (a dropout) the simulator waits instead for the
acknowledgement of that step's ``/clock``, sent once the controller's checks on
its clock (the IMU watch, which may fail safe and say so on ``mode``) ran.
"""
from __future__ import annotations

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from .cdr import Template
from .timers import ClockJumps

# Reliable: a lost acknowledgement would hold a step until lockstep_timeout.
ACK_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class InputAcks:
    """Under ``use_sim_time``, ``input_ack`` of ``node``: one message per input taken. Off otherwise (on the
    wall clock no simulator waits)."""

    def __init__(self, node, cdr_codec: bool = True):
        self.pub = node.create_publisher(Header, "input_ack", ACK_QOS) \
            if node.get_parameter("use_sim_time").value else None
        self._ack = Header()
        self._wires: dict[str, Template] | None = {} if cdr_codec else None    # CDR bytes per topic acknowledged
        self._last_ns: dict[str, int] = {}

    def new(self, topic: str, stamp_ns: int) -> bool:
        """False for a message stamped as the last one on ``topic``: the start of a lockstep flight sends its
        first step's inputs again until they are acknowledged, and they are taken once."""
        if self._last_ns.get(topic) == stamp_ns:
            return False
        self._last_ns[topic] = stamp_ns
        return True

    _jumps = None

    def acknowledge_clock(self, node, answered) -> None:
        """From now on acknowledge each forward /clock update on ``input_ack`` (frame_id ``/clock``) after the
        consumers of the node's clock added before this call (its ClockTimers), unless ``answered(now_ns)``: an
        IMU sample of that stamp was taken, and the simulator waits for the command instead."""
        if self.pub is None:
            return
        jumps = ClockJumps.of(node)

        def moved(now: int, delta: int) -> None:
            if delta > 0 and jumps.sim_time and not answered(now):
                self.acknowledge("/clock", *divmod(now, 1_000_000_000))
        self._jumps = (jumps, jumps.add(moved))

    def destroy(self) -> None:
        if self._jumps is not None:
            jumps, consumer = self._jumps
            jumps.remove(consumer)
            self._jumps = None

    def acknowledge(self, topic: str, sec: int, nanosec: int) -> None:
        """The input on ``topic`` stamped so was taken (after taking it)."""
        if self.pub is None:
            return
        if self._wires is not None:
            wire = self._wires.get(topic)
            if wire is None:
                wire = self._wires[topic] = Template(Header(frame_id=topic), [], stamp="stamp")
            self.pub.publish(wire.pack(sec, nanosec))
            return
        ack = self._ack
        ack.frame_id, ack.stamp.sec, ack.stamp.nanosec = topic, sec, nanosec
        self.pub.publish(ack)


def input_qos(node, wall_clock: QoSProfile) -> QoSProfile:
    """A sensor input's QoS: ``wall_clock`` (best effort, so best-effort drivers connect) on the wall clock;
    under ``use_sim_time`` reliable with the same depth, as a lost sample would hold a lockstep step."""
    if not node.get_parameter("use_sim_time").value:
        return wall_clock
    return QoSProfile(depth=max(wall_clock.depth, 10), reliability=ReliabilityPolicy.RELIABLE)


def stream_qos(rate_hz: float) -> QoSProfile:
    """Reliable, keeping one second of a ``rate_hz`` stream (at least 10) for repair: a reader starved for
    a moment (a recorder on a busy host) gets a sample lost in transport resent instead of a gap."""
    return QoSProfile(depth=max(10, int(rate_hz + 0.5)), reliability=ReliabilityPolicy.RELIABLE)


class TraceFile:
    """The ``timeseries`` parameter: the node's runtime records its side of every step, written to that file
    once, when the node is destroyed (its loop's end, Ctrl-C, a container's shutdown), for `fly --timeseries`."""

    def __init__(self, node, runtime, path: str):
        self.node, self.runtime, self.path = node, runtime, path
        if path:
            runtime.trace = []

    def write(self) -> None:
        if not self.path or self.runtime.trace is None:
            return
        arrays, self.runtime.trace = self.runtime.trace_arrays(), None
        try:
            with open(self.path, "wb") as f:
                np.savez(f, **arrays)
        except OSError as exc:
            self.node.get_logger().error(f"timeseries {self.path}: cannot write ({exc.strerror})")
            return
        rows = next(iter(arrays.values())).shape[0]
        self.node.get_logger().info(f"timeseries: {rows} rows written to {self.path}")
