"""A driver shaped like a real flight controller's bridge, for the check-driver test: its IMU at 250 Hz, a
time-of-flight ranger (INFRARED), frames of a second vehicle (quad1/...), no motor telemetry."""
import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, Range

PREFIX = "quad1/"


class PlatformDriver(Node):
    def __init__(self):
        super().__init__("platform_driver")
        self.imu = self.create_publisher(Imu, "imu/data", 10)
        self.range = self.create_publisher(Range, "sonar/range", 10)
        self.odom = self.create_publisher(Odometry, "odom", 10)
        self.create_subscription(JointState, "command/motor_speed", lambda m: None, 10)
        self.create_timer(1 / 250.0, self._imu)
        self.create_timer(1 / 25.0, self._range)
        self.create_timer(1 / 50.0, self._odom)

    def _imu(self):
        m = Imu()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = PREFIX + "base_link"
        m.orientation.w = 1.0
        m.linear_acceleration.z = 9.81
        self.imu.publish(m)

    def _range(self):
        m = Range(radiation_type=Range.INFRARED, min_range=0.01, max_range=2.0, range=0.3)
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = PREFIX + "range_link"
        self.range.publish(m)

    def _odom(self):
        m = Odometry(child_frame_id=PREFIX + "base_link")
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = PREFIX + "odom"
        m.pose.pose.orientation.w = 1.0
        self.odom.publish(m)


def main():
    rclpy.init()
    node = PlatformDriver()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
