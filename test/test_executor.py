"""Every executor a node may spin on (quad_smc/ros/executors.py: events, single) serves what the stack
uses: messages, timers (on simulated time too), services, parameter services, QoS events; and polls."""
import time

import numpy as np
import pytest
import rclpy  # noqa: E402  (conftest stops the run, naming why, when rclpy cannot start a node)
from rcl_interfaces.msg import Parameter, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from ros_harness import next_domain
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from quad_smc.offline.metrics import LatencyHistogram  # noqa: E402
from quad_smc.ros.executors import EXECUTORS, make_executor  # noqa: E402


@pytest.fixture(params=EXECUTORS)
def pair(request):
    """A node served by the executor under test (``under_test``), another on rclpy's single-threaded one."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain())
    served = rclpy.create_node("served", context=ctx)
    other = rclpy.create_node("other", context=ctx)
    under_test = make_executor(request.param, [served])
    plain = rclpy.executors.SingleThreadedExecutor(context=ctx)
    plain.add_node(other)
    try:
        yield served, other, under_test, plain
    finally:
        under_test.shutdown()
        plain.shutdown()
        served.destroy_node()
        other.destroy_node()
        rclpy.try_shutdown(context=ctx)


def spin_both(under_test, plain, until, seconds=10.0):
    end = time.monotonic() + seconds
    while not until() and time.monotonic() < end:
        under_test.spin_once(0.005)
        plain.spin_once(0.005)
    return until()


@pytest.mark.node
def test_messages_timers_services_and_parameters(pair):
    served, other, under_test, plain = pair
    got, ticks = [], []
    served.create_subscription(String, "topic", lambda m: got.append(m.data), 10)
    served.create_timer(0.01, lambda: ticks.append(1))
    served.create_service(SetBool, "srv", lambda req, res: setattr(res, "success", req.data) or res)
    served.declare_parameter("gain", 1.0)
    pub = other.create_publisher(String, "topic", 10)
    assert spin_both(under_test, plain, lambda: pub.get_subscription_count() > 0 and served.count_publishers("/topic"))
    spin_both(under_test, plain, lambda: False, 0.3)
    pub.publish(String(data="hello"))
    assert spin_both(under_test, plain, lambda: got == ["hello"])
    assert spin_both(under_test, plain, lambda: len(ticks) >= 5)             # a timer created after the executor

    client = other.create_client(SetBool, "/srv")
    assert spin_both(under_test, plain, client.service_is_ready)
    future = client.call_async(SetBool.Request(data=True))
    assert spin_both(under_test, plain, future.done) and future.result().success

    params = other.create_client(SetParameters, "/served/set_parameters")
    assert spin_both(under_test, plain, params.service_is_ready)
    future = params.call_async(SetParameters.Request(parameters=[Parameter(
        name="gain", value=ParameterValue(type=3, double_value=2.5))]))
    assert spin_both(under_test, plain, future.done) and future.result().results[0].successful
    assert served.get_parameter("gain").value == 2.5


@pytest.mark.node
def test_poll_takes_in_order_until_told(pair):
    served, other, under_test, plain = pair
    got = []
    served.create_subscription(String, "a", lambda m: got.append("a" + m.data), 10)
    served.create_subscription(String, "b", lambda m: got.append("b" + m.data), 10)
    pub_a, pub_b = other.create_publisher(String, "a", 10), other.create_publisher(String, "b", 10)
    assert spin_both(under_test, plain, lambda: pub_a.get_subscription_count() and pub_b.get_subscription_count()
                     and served.count_publishers("/a") and served.count_publishers("/b"))
    spin_both(under_test, plain, lambda: False, 0.3)           # both ends matched, not just the publisher's
    pub_b.publish(String(data="1"))
    assert under_test.poll(lambda: got == ["b1"], time.monotonic() + 5.0), got
    assert not under_test.poll(lambda: False, time.monotonic() + 0.01)   # nothing came: gives up at the end


@pytest.mark.node
def test_timers_run_on_simulated_time(pair):
    """A use_sim_time node's timer follows /clock: 10 ticks of 0.1 s over 1 s of simulated time, whatever the
    wall clock did meanwhile."""
    from rclpy.parameter import Parameter as RclpyParameter
    from rosgraph_msgs.msg import Clock
    served, other, under_test, plain = pair
    served.set_parameters([RclpyParameter("use_sim_time", RclpyParameter.Type.BOOL, True)])
    ticks = []
    served.create_timer(0.1, lambda: ticks.append(served.get_clock().now().nanoseconds))
    clock = other.create_publisher(Clock, "/clock", 10)
    assert spin_both(under_test, plain, lambda: clock.get_subscription_count() > 0)
    spin_both(under_test, plain, lambda: False, 0.3)
    for ms in range(0, 1001, 10):                       # 1 s of simulated time in 10 ms steps, fast
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(10_000_000 * (ms // 10) + 5_000_000_000, 1_000_000_000)
        clock.publish(msg)
        spin_both(under_test, plain, lambda: False, 0.005)
    assert spin_both(under_test, plain, lambda: len(ticks) >= 10, 2.0), ticks
    assert all(5_000_000_000 <= t <= 6_000_000_000 for t in ticks), ticks   # simulated time, not the wall's


@pytest.mark.node
def test_latency_histogram_summary():
    h = LatencyHistogram(resolution=1e-5, limit=0.1, late_after=0.002)
    for ms in [0.3] * 90 + [1.0] * 9 + [5.0, 250.0]:
        h.record(ms / 1e3)
    s = h.summary()
    assert s["samples"] == 101 and s["median_ms"] == pytest.approx(0.31, abs=0.011)
    assert s["p99_ms"] == pytest.approx(5.0, abs=0.011)     # the 100th of 101 values
    assert s["max_ms"] == pytest.approx(250.0) and s["late_share"] == pytest.approx(2 / 101)


@pytest.mark.node
def test_latency_histogram_bins_as_one_record_at_a_time_would():
    """Records kept and binned together (past FOLD_EVERY, and at a read) land in the bins that binning each
    at once gives: ``int(seconds / resolution)``, the last bin beyond the limit, none below zero."""
    h = LatencyHistogram(resolution=1e-5, limit=0.1, late_after=0.002)
    values = np.random.default_rng(3).exponential(0.003, h.FOLD_EVERY + 1000).tolist() + [0.0, -1e-6, 7.0]
    expected = np.zeros_like(h.counts)
    for seconds in values:
        h.record(seconds)
        expected[min(int(seconds / 1e-5) if seconds > 0 else 0, expected.size - 1)] += 1
    assert h.n == len(values) and h.counts.tolist() == expected.tolist()
    assert h.max == 7.0 and h.late == sum(v > 0.002 for v in values)


@pytest.mark.node
def test_qos_events_are_served(pair):
    """An incompatible-QoS event (a reliable reader, a best-effort writer) reaches its callback."""
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    served, other, under_test, plain = pair
    events = []
    served.create_subscription(String, "qos", lambda m: None, QoSProfile(depth=1),
                               event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append))
    other.create_publisher(String, "qos", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert spin_both(under_test, plain, lambda: bool(events))
    assert events[0].total_count >= 1


@pytest.mark.node
def test_latency_histogram_counts_missing_answers_as_late():
    h = LatencyHistogram(resolution=1e-5, limit=0.1, late_after=0.002)
    for _ in range(98):
        h.record(0.0003)
    h.record_missing()
    h.record_missing()
    s = h.summary()
    assert s["samples"] == 100 and s["missing"] == 2 and s["late_share"] == pytest.approx(0.02)
    assert s["median_ms"] == pytest.approx(0.31, abs=0.011) and s["p99_ms"] == float("inf")
    assert s["max_ms"] == pytest.approx(0.3)         # of the answers that came


_SIGNAL_IN_A_CALLBACK = """
import os, signal, time
from quad_smc.ros.executors import init_rclpy, make_executor, stop_between_callbacks
from std_msgs.msg import String
import rclpy
init_rclpy(domain_id=%d)
node, done = rclpy.create_node("signalled"), []
pub = node.create_publisher(String, "after", 10)

def callback(msg):
    os.kill(os.getpid(), signal.%s)      # the signal lands inside this callback ...
    time.sleep(0.05)
    pub.publish(String(data="finished"))  # ... which still runs to its end
    done.append(msg.data)

node.create_subscription(String, "ping", callback, 10)
executor = make_executor("%s", [node])
stop_between_callbacks(executor)
ping = node.create_publisher(String, "ping", 10)
ping.publish(String(data="ping"))
end = time.monotonic() + 20
try:
    while node.context.ok() and time.monotonic() < end:
        executor.spin_once(0.5)
except rclpy.executors.ExternalShutdownException:    # how a spin ends on a context shut down under it
    pass
print("stopped" if not node.context.ok() else "still running", done)
"""


@pytest.mark.graph
@pytest.mark.parametrize("kind", EXECUTORS)
@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_during_a_callback_stops_the_node_after_it(kind, signame):
    """With rclpy's own handler a Ctrl-C raised KeyboardInterrupt inside whichever callback ran, and the
    EventsExecutor logged it FATAL with a traceback (most of a lockstep flight's time is in callbacks)."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", _SIGNAL_IN_A_CALLBACK % (next_domain(), signame, kind)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip() == "stopped ['ping']", out.stdout + out.stderr
    assert "Traceback" not in out.stderr and "FATAL" not in out.stderr and "Failed" not in out.stderr, out.stderr


@pytest.mark.node
def test_the_loops_running_flag_follows_its_context_down():
    """`pacing.Running` says what `Context.ok()` says: up while the context is, down from its shutdown on
    (try_shutdown and shutdown alike), and down at once when made for a context already shut down."""
    from quad_smc.ros.pacing import Running
    for stop in ("try_shutdown", "shutdown"):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=next_domain())
        running = Running(context)
        assert running.up and context.ok()
        getattr(context, stop)()
        assert not running.up and not context.ok()
        assert not Running(context).up
