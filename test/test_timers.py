"""ClockTimer (quad_smc/ros/timers.py): a period of the node's clock, on /clock's jumps under simulated time."""
import time

import pytest
import rclpy  # noqa: E402  (conftest stops the run, naming why, when rclpy cannot start a node)
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import next_domain
from rosgraph_msgs.msg import Clock  # noqa: E402

from quad_smc.ros.executors import make_executor  # noqa: E402
from quad_smc.ros.qos import CLOCK_QOS  # noqa: E402
from quad_smc.ros.timers import ClockTimer  # noqa: E402

pytestmark = pytest.mark.node


@pytest.fixture
def sim_time():
    """A node on simulated time, a /clock publisher beside it, one EventsExecutor; ``tick(ns)`` publishes a
    /clock and serves until the node clock shows it."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain())
    node = rclpy.create_node("timed", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)])
    source = rclpy.create_node("clock", context=ctx)
    pub = source.create_publisher(Clock, "/clock", CLOCK_QOS)
    executor = make_executor("events", [node, source])

    def tick(ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        end = time.monotonic() + 10
        while node.get_clock().now().nanoseconds != ns and time.monotonic() < end:
            pub.publish(msg)
            executor.poll(lambda: node.get_clock().now().nanoseconds == ns, time.monotonic() + 0.05)
        assert node.get_clock().now().nanoseconds == ns
    try:
        yield node, tick, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        source.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_on_simulated_time_it_runs_at_the_first_update_at_or_past_each_due_time(sim_time):
    node, tick, _ = sim_time
    seen = []
    timer = ClockTimer(node, 0.010, lambda: seen.append(node.get_clock().now().nanoseconds))
    ms = 1_000_000
    for t in (5, 10, 15, 20, 24, 29, 30, 75, 79, 80, 81):          # ms; 30 -> 75: a jump over four periods
        tick(t * ms)
    assert seen == [10 * ms, 20 * ms, 30 * ms, 75 * ms, 80 * ms]    # once per update, due times on the 10 ms grid
    assert not list(node.timers)                                    # no rclpy timer on simulated time
    tick(40 * ms)                                                   # back in time (a replay restarted)
    for t in (45, 49, 50):
        tick(t * ms)
    assert seen[5:] == [50 * ms]
    timer.destroy()
    tick(90 * ms)
    assert seen[5:] == [50 * ms]


def test_on_the_system_clock_it_is_an_rclpy_timer_and_follows_a_switch_of_time_source(sim_time):
    node, tick, executor = sim_time
    seen = []
    ClockTimer(node, 0.010, lambda: seen.append(1))
    tick(5_000_000)
    node.set_parameters([Parameter("use_sim_time", value=False)])    # ROS time deactivated: the system clock
    assert len(list(node.timers)) == 1
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(0.05)
    assert 20 <= len(seen) <= 110                                   # about every 10 ms of wall time
    node.set_parameters([Parameter("use_sim_time", value=True)])
    assert not list(node.timers)


def test_node_time_is_the_clock_s_time_through_steps_a_jump_back_and_a_switch_to_the_system_clock(sim_time):
    """NodeTime (the controller's per-sample clock read) keeps the time /clock set, by the jumps' deltas:
    after every update it equals the node clock's own reading, also after time went back (a replay
    restarted) and once the node leaves simulated time."""
    from quad_smc.ros.timers import NodeTime
    node, tick, _ = sim_time
    kept = NodeTime(node)
    assert kept.sim_time and kept.now_ns() == node.get_clock().now().nanoseconds
    for ns in (10_000_000, 20_000_000, 20_000_001, 5_000_000, 1_000_000_000, 1_010_000_000):
        tick(ns)
        assert kept.now_ns() == ns
    node.set_parameters([Parameter("use_sim_time", value=False)])
    assert not kept.sim_time and abs(kept.now_ns() - time.time_ns()) < 1_000_000_000     # the system clock's
    kept.destroy()


def test_a_node_s_clock_consumers_share_one_jump_callback_and_run_in_the_order_added(sim_time):
    """ClockJumps: the NodeTime, two ClockTimers and one more consumer of a node cost one rclpy jump callback
    per /clock update, not four; each sees the updated time, in the order added; the last one gone, it is
    unregistered."""
    from quad_smc.ros.timers import ClockJumps, NodeTime
    node, tick, _ = sim_time
    clock, made = node.get_clock(), []
    create = clock.create_jump_callback
    clock.create_jump_callback = lambda *a, **k: made.append(1) or create(*a, **k)
    seen, ms = [], 1_000_000
    kept = NodeTime(node)
    fast = ClockTimer(node, 0.010, lambda: seen.append(("10 ms", kept.now_ns())))
    slow = ClockTimer(node, 0.020, lambda: seen.append(("20 ms", kept.now_ns())))
    jumps = ClockJumps.of(node)
    last = jumps.add(lambda now, delta: seen.append(("moved", now, delta)))
    for t in (10, 20):
        tick(t * ms)
    assert len(made) == 1
    assert seen == [("10 ms", 10 * ms), ("moved", 10 * ms, 10 * ms),
                    ("10 ms", 20 * ms), ("20 ms", 20 * ms), ("moved", 20 * ms, 10 * ms)]
    for consumer in (fast, slow, kept):
        consumer.destroy()
    jumps.remove(last)
    assert not hasattr(node, "_quad_clock_jumps")
    tick(30 * ms)
    assert len(seen) == 5
