"""The controller's side of a lockstep step: each input it takes, acknowledged.

A lockstep simulator sends a step's sonar sample and odometry (the tracker
answers that with a setpoint) before the step's IMU sample, and sends the IMU
sample only once the controller has acknowledged them on ``input_ack``
(std_msgs/Header: ``frame_id`` the input's topic, ``stamp`` its stamp). So the
controller takes the same inputs before each IMU sample as the offline run
does, however the host schedules the processes (docs/architecture.md).
"""
from __future__ import annotations

from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

# Reliable: a lost acknowledgement would hold a step until lockstep_timeout.
ACK_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class InputAcks:
    """Under ``use_sim_time``, ``input_ack`` of ``node``: one message per input taken. Off otherwise (on the
    wall clock no simulator waits)."""

    def __init__(self, node):
        self.pub = node.create_publisher(Header, "input_ack", ACK_QOS) \
            if node.get_parameter("use_sim_time").value else None
        self._ack = Header()
        self._last_ns: dict[str, int] = {}

    def new(self, topic: str, stamp_ns: int) -> bool:
        """False for a message stamped as the last one on ``topic``: the start of a lockstep flight sends its
        first step's inputs again until they are acknowledged, and they are taken once."""
        if self._last_ns.get(topic) == stamp_ns:
            return False
        self._last_ns[topic] = stamp_ns
        return True

    def acknowledge(self, topic: str, sec: int, nanosec: int) -> None:
        """The input on ``topic`` stamped so was taken (after taking it)."""
        if self.pub is not None:
            ack = self._ack
            ack.frame_id, ack.stamp.sec, ack.stamp.nanosec = topic, sec, nanosec
            self.pub.publish(ack)


def input_qos(node, wall_clock: QoSProfile) -> QoSProfile:
    """A sensor input's QoS: ``wall_clock`` (best effort, so best-effort drivers connect) on the wall clock;
    under ``use_sim_time`` reliable with the same depth, as a lost sample would hold a lockstep step."""
    if not node.get_parameter("use_sim_time").value:
        return wall_clock
    return QoSProfile(depth=max(wall_clock.depth, 10), reliability=ReliabilityPolicy.RELIABLE)
