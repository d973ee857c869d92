"""A stand-in hardware driver for the check-driver tests: publishes what check-driver listens to, on
timers; a subclass says how it departs from the simulator (broken_driver.py, platform_driver.py). It has no
command watchdog: a command's speeds stay."""
import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, Range


class Driver(Node):
    node_name = "fake_driver"
    prefix = ""                             # of every frame id
    imu_frame = "base_link"
    rates = {"imu": 500.0, "range": 50.0, "odom": 100.0}
    range_sample = Range(radiation_type=Range.ULTRASOUND, min_range=0.02, max_range=4.0, range=0.5)
    range_frame = "sonar_link"
    motor_telemetry = True                  # motor_speeds with each odometry sample

    def __init__(self):
        super().__init__(self.node_name)
        self.imu = self.create_publisher(Imu, "imu/data", 10)
        self.range = self.create_publisher(Range, "sonar/range", 10)
        self.odom = self.create_publisher(Odometry, "odom", 10)
        self.motors = self.create_publisher(JointState, "motor_speeds", 10) if self.motor_telemetry else None
        self.speed = [0.0] * 4
        self.create_subscription(JointState, "command/motor_speed", self._on_command, 10)
        self.create_timer(1 / self.rates["imu"], self._imu)
        self.create_timer(1 / self.rates["range"], self._range)
        self.create_timer(1 / self.rates["odom"], self._odom)

    def _on_command(self, msg):
        self.speed = list(msg.velocity)

    def _imu(self):
        m = Imu()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.prefix + self.imu_frame
        m.orientation.w = 1.0
        m.linear_acceleration.z = 9.81
        self.imu.publish(m)

    def _range(self):
        m = self.range_sample
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.prefix + self.range_frame
        self.range.publish(m)

    def _odom(self):
        m = Odometry(child_frame_id=self.prefix + "base_link")
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.prefix + "odom"
        m.pose.pose.orientation.w = 1.0
        self.odom.publish(m)
        if self.motors is not None:
            j = JointState(name=["rotor_1", "rotor_2", "rotor_3", "rotor_4"], velocity=self.speed)
            j.header.stamp = m.header.stamp
            self.motors.publish(j)


def main(driver_class) -> None:
    rclpy.init()
    node = driver_class()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
