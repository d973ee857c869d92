"""The QoS profiles of the stack's topics, named by what they carry (docs/interfaces.md lists each topic's).

The lockstep topics' profiles are :mod:`.lockstep`'s: reliable and deep enough for a step's inputs.
"""
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

SENSOR_QOS = qos_profile_sensor_data                      # best effort: also takes best-effort drivers
# Best effort as SensorDataQoS, with room for a burst: in lockstep the simulator does not wait for the
# tracker, whose odometry comes several times faster than real time and must not overflow a queue of 5.
SENSOR_BURST_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
COMMAND_QOS = QoSProfile(depth=1)                          # reliable, latest only
# A state that changes seldom: kept for subscribers that join later (a latched topic in ROS 1 terms).
LATCHED_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # what rclpy's TimeSource expects
