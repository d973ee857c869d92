"""The controller node's sensor ages under simulated time, in-process, on a /clock that steps and lags."""
from pathlib import Path

import pytest

from ros_harness import next_domain

rclpy = pytest.importorskip("rclpy")

CONFIG = Path(__file__).resolve().parents[1] / "config" / "controllers" / "large.yaml"
CLOCK_STEP_NS = 10_000_000          # /clock at 100 Hz
SAMPLE_NS = 2_000_000               # IMU at 500 Hz


@pytest.fixture()
def controller():
    from quad_smc.nodes.attitude_controller import AttitudeController
    from std_srvs.srv import SetBool
    rclpy.init(args=["ctl", "--ros-args", "--params-file", str(CONFIG), "-p", "use_sim_time:=true",
                     "-p", "cpu_wake_latency_us:=-1"], domain_id=next_domain())
    node = AttitudeController()
    node.command_pub.publish = lambda raw: None
    try:
        node._on_arm(SetBool.Request(data=True), SetBool.Response())
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def fly(ctl, until_ns: int, silent: range = range(0), lag_steps=lambda stamp: 1, stamp_offset_ns: int = 0) -> list:
    """IMU samples every 2 ms, except those stamped in ``silent``; the node's clock steps at 100 Hz and
    runs ``lag_steps(stamp)`` steps behind them (/clock goes out after the sample it belongs to). The
    watch ticks on every clock step. Returns (clock, silence by the clock, imu_age_s, mode) per tick."""
    from rclpy.serialization import serialize_message
    from rclpy.time import Time
    from sensor_msgs.msg import Imu
    msg, ticks, clock_ns, last_ns = Imu(), [], None, None
    msg.orientation.w, msg.linear_acceleration.z = 1.0, 9.81
    for stamp in range(SAMPLE_NS, until_ns, SAMPLE_NS):
        lagged = max(stamp // CLOCK_STEP_NS - lag_steps(stamp), 0) * CLOCK_STEP_NS
        if lagged != clock_ns:
            clock_ns = lagged
            ctl.get_clock().set_ros_time_override(Time(nanoseconds=clock_ns))
            ctl._watch_sensors()
            if last_ns is not None:
                ticks.append((clock_ns, (clock_ns - last_ns) / 1e9, float(ctl.diagnostics()["imu_age_s"]), ctl.mode))
        if stamp not in silent:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp + stamp_offset_ns, 1_000_000_000)
            msg.angular_velocity.x = stamp * 1e-12         # a live sensor: never the same sample twice
            ctl._on_imu(serialize_message(msg))
            last_ns = stamp
    return ticks


def test_imu_age_on_a_lagging_clock_never_exceeds_the_true_silence(controller):
    ticks = fly(controller, 300_000_000, lag_steps=lambda stamp: 1 + stamp // 50_000_000 % 3)
    assert len(ticks) > 20
    for clock_ns, silence, age, _ in ticks:
        assert age <= max(silence, 0.0) + 1e-9, (clock_ns, silence, age)
    assert all(mode == "armed" for *_, mode in ticks)


def test_a_gap_shorter_than_sensor_timeout_is_not_silence_on_a_lagging_clock(controller):
    # 48 ms without a sample (the timeout is 50 ms); the last one before the gap arrived on a clock three
    # steps behind, which then caught up (/clock held up): counted from that arrival, the gap would
    # read 80-90 ms on two ticks.
    ticks = fly(controller, 400_000_000, silent=range(100_000_000, 150_000_000),
                lag_steps=lambda stamp: 3 if stamp < 100_000_000 else 0)
    assert all(mode == "armed" for *_, mode in ticks), ticks


def test_a_long_gap_is_caught_once_the_clock_shows_it(controller):
    ticks = fly(controller, 400_000_000, silent=range(100_000_000, 400_000_000))
    failed = [(clock_ns, silence) for clock_ns, silence, _, mode in ticks if mode == "failsafe"]
    assert failed, ticks
    clock_ns, silence = failed[0]
    # Never before the timeout (50 ms) has passed on the clock; at the latest on the tick after the
    # first that shows it (the confirming one).
    assert 0.05 < silence <= 0.05 + 2 * CLOCK_STEP_NS / 1e9 + 1e-9, failed[0]


def test_stamps_on_another_timeline_do_not_hide_a_silence(controller):
    # A driver stamping the system clock in a graph on simulated time: its stamps are years ahead of
    # the clock. Were they taken as the samples' times, no silence would ever show.
    ticks = fly(controller, 400_000_000, silent=range(100_000_000, 400_000_000), stamp_offset_ns=1_765_000_000 * 10**9)
    assert any(mode == "failsafe" for *_, mode in ticks), ticks


@pytest.mark.parametrize("start_on_arming", [True, False])
def test_the_tracker_runs_its_mission_only_while_the_controller_is_armed(start_on_arming):
    """In-process, odometry at rest on the ground: a setpoint holding the vehicle until ``mode`` says armed
    (or at once with ``start_on_arming: false``); a mission from the first sample after, restarted on re-arming."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from quad_smc.nodes.position_tracker import PositionTrackerNode
    from quad_smc.nodes.wire import decode_pose_stamped
    tracker_yaml = CONFIG.parents[1] / "tracker.yaml"
    rclpy.init(args=["trk", "--ros-args", "--params-file", str(tracker_yaml), "-p",
                     f"start_on_arming:={str(start_on_arming).lower()}"], domain_id=next_domain())
    node = PositionTrackerNode()
    sent = []
    node.pub.publish = sent.append
    odom = Odometry()
    odom.pose.pose.orientation.w = 1.0

    def feed(first: int, count: int) -> list:
        for i in range(first, first + count):
            odom.header.stamp.sec, odom.header.stamp.nanosec = divmod(i * 10_000_000, 1_000_000_000)
            node._on_odom(serialize_message(odom))
        out = [decode_pose_stamped(raw)[2][2] for raw in sent]      # the setpoints' z
        sent.clear()
        return out

    try:
        before = feed(1, 200)                         # 2 s on the ground, no mode yet
        if start_on_arming:
            assert before == [0.0] * 200 and node.tracker is None
            node._on_mode(String(data="disarmed"))
            assert feed(201, 100) == [0.0] * 100
            node._on_mode(String(data="armed"))
            climb = feed(301, 100)
            assert node.tracker is not None and climb[0] < 0.01 and 0.3 < climb[-1] < 0.6     # from the ground
            node._on_mode(String(data="emergency_stop"))
            assert node.tracker is None and feed(401, 50) == [0.0] * 50
            node._on_mode(String(data="armed"))
            assert feed(451, 1)[0] < 0.01                     # restarted from the ground (was at 0.4 m)
        else:
            assert node.tracker is not None and before[0] < 0.01 and before[-1] > 0.6
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
