"""The stand-in driver as a managed (lifecycle) node, for the check-driver and fly tests: it starts unconfigured
and implements the transitions docs/hardware.md names. configure: its publishers and command subscription (the
"link"); activate: the sensor streams, and commands taken; deactivate: the motors to zero, streams stopped;
shutdown: everything closed. Each transition is logged, so the tests read which came. Unlike fake_driver.py it
has the contract's command watchdog. It stands on the ground (its ranger reads its minimum range) and has no
physics: a flight with it proves the handshake, not the laws.
"""
import random

from fake_driver import Driver, main
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import Imu, JointState, Range


class ManagedDriver(LifecycleNode):
    prefix, imu_frame, range_frame, motor_telemetry = "", "base_link", "sonar_link", True
    rates = Driver.rates
    range_sample = Range(radiation_type=Range.ULTRASOUND, min_range=0.02, max_range=4.0, range=0.02)
    _range, _odom = Driver._range, Driver._odom

    def __init__(self):
        super().__init__("managed_driver")
        self.speed, self.streams, self.active = [0.0] * 4, [], False
        self.last_command = self.get_clock().now()

    def on_configure(self, state):
        self.imu = self.create_publisher(Imu, "imu/data", 10)
        self.range = self.create_publisher(Range, "sonar/range", 10)
        self.odom = self.create_publisher(Odometry, "odom", 10)
        self.motors = self.create_publisher(JointState, "motor_speeds", 10)
        self.commands = self.create_subscription(JointState, "command/motor_speed", self._on_command, 10)
        self.get_logger().info("transition: configure")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.active = True
        self.streams = [self.create_timer(1 / self.rates["imu"], self._imu),
                       self.create_timer(1 / self.rates["range"], self._range),
                       self.create_timer(1 / self.rates["odom"], self._watched_odom)]
        self.get_logger().info("transition: activate")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self.active, self.speed = False, [0.0] * 4
        self._odom()                           # the motors' zero, said once
        for timer in self.streams:
            self.destroy_timer(timer)
        self.streams = []
        self.get_logger().info("transition: deactivate (motors to zero)")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        for entity in (self.imu, self.range, self.odom, self.motors):
            self.destroy_publisher(entity)
        self.destroy_subscription(self.commands)
        self.get_logger().info("transition: cleanup")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self.active, self.speed = False, [0.0] * 4
        self.get_logger().info("transition: shutdown")
        return TransitionCallbackReturn.SUCCESS

    def _imu(self):
        m = Imu()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.imu_frame
        m.orientation.w = 1.0
        # A little noise, as a real gyro has: exact repeats are a stuck sensor to the controller.
        m.angular_velocity.x, m.angular_velocity.y = random.gauss(0.0, 1e-4), random.gauss(0.0, 1e-4)
        m.linear_acceleration.z = 9.81 + random.gauss(0.0, 1e-3)
        self.imu.publish(m)

    def _on_command(self, msg):
        if self.active:                        # inactive: commands are not taken
            self.speed, self.last_command = list(msg.velocity), self.get_clock().now()

    def _watched_odom(self):
        if (self.get_clock().now() - self.last_command).nanoseconds > 100_000_000:    # the 0.1 s watchdog
            self.speed = [0.0] * 4
        self._odom()


if __name__ == "__main__":
    main(ManagedDriver)
