"""A deliberately broken driver for the check-driver test: wrong IMU frame, wrong IMU rate, no watchdog."""
from fake_driver import Driver, main


class Broken(Driver):
    node_name = "broken_driver"
    imu_frame = "imu_link"                                 # wrong frame
    rates = {**Driver.rates, "imu": 200.0}                 # 200 Hz instead of 500


if __name__ == "__main__":
    main(Broken)
