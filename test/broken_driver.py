"""A deliberately broken driver for the check-driver test: wrong IMU frame, wrong IMU rate, no watchdog."""
import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, Range


class Broken(Node):
    def __init__(self):
        super().__init__("broken_driver")
        self.imu = self.create_publisher(Imu, "imu/data", 10)
        self.sonar = self.create_publisher(Range, "sonar/range", 10)
        self.odom = self.create_publisher(Odometry, "odom", 10)
        self.motors = self.create_publisher(JointState, "motor_speeds", 10)
        self.speed = [0.0] * 4
        self.create_subscription(JointState, "command/motor_speed", self._on_command, 10)
        self.create_timer(1 / 200.0, self._imu)         # 200 Hz instead of 500
        self.create_timer(1 / 50.0, self._sonar)
        self.create_timer(1 / 100.0, self._odom)

    def _on_command(self, msg):
        self.speed = list(msg.velocity)                 # and never times out: no watchdog

    def _imu(self):
        m = Imu()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "imu_link"                  # wrong frame
        m.orientation.w = 1.0
        m.linear_acceleration.z = 9.81
        self.imu.publish(m)

    def _sonar(self):
        m = Range(radiation_type=Range.ULTRASOUND, min_range=0.02, max_range=4.0, range=0.5)
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "sonar_link"
        self.sonar.publish(m)

    def _odom(self):
        m = Odometry(child_frame_id="base_link")
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "odom"
        m.pose.pose.orientation.w = 1.0
        self.odom.publish(m)
        j = JointState(name=["rotor_1", "rotor_2", "rotor_3", "rotor_4"], velocity=self.speed)
        j.header.stamp = m.header.stamp
        self.motors.publish(j)


def main():
    rclpy.init()
    node = Broken()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
