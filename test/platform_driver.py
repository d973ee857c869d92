"""A driver shaped like a real flight controller's bridge, for the check-driver test: its IMU at 250 Hz, a
time-of-flight ranger (INFRARED), frames of a second vehicle (quad1/...), no motor telemetry."""
from fake_driver import Driver, main
from sensor_msgs.msg import Range


class PlatformDriver(Driver):
    node_name = "platform_driver"
    prefix = "quad1/"
    rates = {"imu": 250.0, "range": 25.0, "odom": 50.0}
    range_sample = Range(radiation_type=Range.INFRARED, min_range=0.01, max_range=2.0, range=0.3)
    range_frame = "range_link"
    motor_telemetry = False


if __name__ == "__main__":
    main(PlatformDriver)
