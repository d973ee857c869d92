"""How the simulator steps: in lockstep with the controller, or on the wall clock.

In lockstep it publishes an IMU sample and waits for the command answering it
(matched by stamp); simulated time holds at the first sample until the
controller has answered it. On the wall clock it prepares each sample ahead and
sends it at its time (BENCHMARKS.md has the measurements behind the waits).
"""
from __future__ import annotations

import time

from quad_sim.config import ConfigError

# In real time, the next sample is prepared (plant step, sensor models, encoding: ~0.1 ms) this long
# before it is due, so that at its time it only has to be sent.
PREPARE_LEAD_S = 0.0003


def full_name(node, topic: str) -> str:
    """``topic`` as the graph names it: absolute, or below the node's namespace."""
    return topic if topic.startswith("/") else f"{node.get_namespace().rstrip('/')}/{topic}"


def wait_for_subscribers(node, executor) -> None:
    """Spin until every topic of ``wait_for_subscribers`` (``TOPIC`` or ``TOPIC:N``) has a subscriber (N of
    them): simulated time starts then."""
    publishers = {pub.topic_name: pub for pub in node.publishers}
    wanted = []
    for entry in node.params["wait_for_subscribers"]:
        topic, _, count = entry.partition(":")        # ':' is in no ROS name
        name = full_name(node, topic)
        if name not in publishers:
            raise ConfigError(f"parameter 'wait_for_subscribers': '{topic}' is not a topic this node "
                              f"publishes (expected one of {', '.join(sorted(publishers))})")
        if count and not (count.isdigit() and int(count) >= 1):
            raise ConfigError(f"parameter 'wait_for_subscribers': '{entry}': expected TOPIC or TOPIC:N with N a "
                              f"whole number of at least 1")
        wanted.append((publishers[name], int(count or 1)))
    if wanted:
        node.get_logger().info("waiting for subscribers on " +
                               ", ".join(f"{p.topic_name} ({n})" for p, n in wanted))
    while node.context.ok() and not all(p.get_subscription_count() >= n for p, n in wanted):
        executor.spin_once(0.05)


def without_other_end(node, topics, check: str = "") -> list[str]:
    """The topics (relative to the node's namespace, or absolute) of ``topics`` whose other end is not yet in
    the graph: no publisher for one the node takes, no subscriber for one it publishes. ``check``: a parameter
    name; a topic the node neither takes nor publishes is then a ConfigError naming it."""
    taken = {s.topic_name for s in node.subscriptions}
    ends = taken | {p.topic_name for p in node.publishers}
    missing = []
    for entry in topics:
        topic, _, count = entry.partition(":")        # TOPIC:N: N other ends
        name = full_name(node, topic)
        if check and name not in ends:
            raise ConfigError(f"parameter '{check}': '{topic}' is no topic this node takes or publishes "
                              f"(expected one of {', '.join(sorted(ends))})")
        if check and count and not (count.isdigit() and int(count) >= 1):
            raise ConfigError(f"parameter '{check}': '{entry}': expected TOPIC or TOPIC:N with N a whole number "
                              f"of at least 1")
        if (node.count_publishers(name) if name in taken else node.count_subscribers(name)) < int(count or 1):
            missing.append(entry)
    return missing


def send_prepared(node) -> bool:
    """A simulator's ``send_prepared`` (the one-vehicle's and the fleet's): publish what its ``publish_due``
    prepared (``_outbox``); the step's IMU messages (``_prepared_imus``, (publisher, message) pairs) become
    the awaited ones, which :func:`resend_awaited` sends again. True when an IMU sample went out."""
    if node._outbox is None:
        return False
    outbox, node._outbox = node._outbox, None
    if node._imu_out:
        node._awaiting, node._awaited_msgs = node._prepared_stamp, node._prepared_imus
    sent_at = time.monotonic()
    for publisher, msg in outbox:
        publisher.publish(msg)
    if node._imu_out:   # callbacks run on this thread only: the answer cannot come before this line
        node.latency.sent(node._awaiting, sent_at if node._due_at is None else min(node._due_at, sent_at), sent_at)
    return node._imu_out


def resend_awaited(node) -> None:
    """Publish the awaited IMU samples again (same stamps): the hold at the start of a lockstep flight."""
    for publisher, msg in node._awaited_msgs:
        publisher.publish(msg)


def poll_command(node, executor, end: float) -> None:
    """Busy-take the command answering the IMU sample just sent (a fleet's: every vehicle's), until ``end``
    (monotonic) at most.

    The answer comes within a fraction of a millisecond; taking it in a loop (yielding the CPU
    between tries) beats a wait that puts this thread to sleep and has the middleware wake it.
    """
    executor.poll(lambda: node.last_command_stamp == node._awaiting, end)


def await_inputs(node, executor, timeout: float, t_ns: int, hold: bool = False) -> None:
    """Take callbacks (in a container, the controller's and the tracker's too) until the controller has
    acknowledged every input sent. ``hold`` (the first step): sent again every ``timeout`` s of wall time
    until it has, said every HOLD_REPORT_S s. Else after ``timeout`` s they are given up: said, counted."""
    if executor.poll(lambda: not node.inputs_awaited, time.monotonic() + node.params["command_poll"]):
        return
    deadline = said = time.monotonic()
    deadline += timeout
    while node.inputs_awaited and node.context.ok():
        remaining = deadline - time.monotonic()
        if remaining > 0:
            executor.spin_once(timeout_sec=remaining)
            continue
        missing = ", ".join(f"{topic} at {min(s) / 1e9:.3f} s" for topic, s in node.awaited_inputs.items() if s)
        if hold:
            node.resend_inputs()
            deadline = time.monotonic() + timeout
            if time.monotonic() - said >= HOLD_REPORT_S:
                said = time.monotonic()
                node.get_logger().warning(f"simulated time holds at t = {t_ns / 1e9:.3f} s: the controller has "
                                          f"not acknowledged {missing} yet (lockstep_inputs; are the controller "
                                          "and the tracker running?)")
            continue
        silent = [topic for topic, stamps in node.awaited_inputs.items() if stamps]
        node.get_logger().warning(f"the IMU sample at t = {t_ns / 1e9:.3f} s waited {timeout:g} s for inputs "
                                  f"the controller did not acknowledge ({missing}): sent without them, and "
                                  f"{', '.join(silent)} no longer waited for; this flight is no longer a function "
                                  "of its inputs alone")
        node.stats["input_timeouts"] += 1
        node.stats["silent"] = missing
        for topic in silent:
            del node.awaited_inputs[topic]
        return


HOLD_REPORT_S = 5.0     # while simulated time holds at its start, say so this often [s, wall]


def hold_for_the_first_answer(node, executor, timeout: float) -> None:
    """In lockstep, simulated time holds at the first IMU sample until the controller answers it: sent again
    every ``timeout`` s of wall time (a first sample may reach a subscription still being matched; the
    controller answers a repeated stamp again without taking it twice), said every HOLD_REPORT_S s."""
    said = time.monotonic()
    while node.context.ok() and node.last_command_stamp != node._awaiting:
        deadline = time.monotonic() + timeout
        while (node.context.ok() and node.last_command_stamp != node._awaiting
               and (left := deadline - time.monotonic()) > 0):
            executor.spin_once(timeout_sec=left)
        if node.last_command_stamp != node._awaiting and node.context.ok():
            node.resend_awaited()
            if time.monotonic() - said >= HOLD_REPORT_S:
                said = time.monotonic()
                node.get_logger().warning(f"simulated time holds at t = {node.sim.t_ns / 1e9:.3f} s: no command "
                                          "has answered the first IMU sample yet (is a controller running?)")


class Running:
    """Whether ``context`` is up, as ``context.ok()`` would say, read as a flag.

    rclpy's ``Context.ok()`` takes a lock and the C context's guard (2.4 us in-process), and the loops ask on
    every step and every turn of a busy wait. The flag is cleared by the context's shutdown callback
    (``Context.on_shutdown``: ``shutdown`` and ``try_shutdown`` run it; at once if it is already down).
    """

    def __init__(self, context):
        self.up = True
        context.on_shutdown(self._down)     # held weakly by the context: the loop holds this object

    def _down(self) -> None:
        self.up = False


def serve_until(executor, target: float, running: Running, spin: float = 0.0) -> None:
    """Serve callbacks until monotonic ``target``, the next sample's place on the wall clock: in the executor
    until ``spin`` s before it, then busy-waiting the rest (``real_time_spin``), so that the sample goes out on
    time. Already late, it still takes what arrived. The simulator's and the test stand's real-time pacing,
    while their context is ``running``."""
    served = False
    while running.up and (left := target - time.monotonic()) > spin:
        executor.spin_once(timeout_sec=left - spin)
        served = True
    if not served:
        executor.spin_once(timeout_sec=0.0)
    while running.up and time.monotonic() < target:
        pass


def spin_flight(node, executor) -> None:
    """The simulator node's loop until shutdown: lockstep while the controller answers, else real time. In
    lockstep simulated time starts only once the controller has answered the first IMU sample."""
    p = node.params        # read once: every simulator parameter is read-only
    lockstep, timeout, command_poll = p["lockstep"], p["lockstep_timeout"], p["command_poll"]
    real_time_factor, spin = p["real_time_factor"], p["real_time_spin"]
    wait_for_subscribers(node, executor)
    if node.clock_pub is None:
        # Stamped on the system clock (no /clock, a driver's stamps): simulated time starts now, so the stamps
        # are the wall time of their samples, not late by the start-up (a warm-up's compiling, the waits).
        node.stamp_offset_ns = time.time_ns() - node.sim.t_ns
    first, running = lockstep, Running(node.context)
    period = node.sim.imu_every * node.sim.dt_ns / 1e9
    wall0 = time.monotonic()
    sim0 = 0.0
    while running.up:
        t_ns = node.sim.t_ns
        if lockstep and (first or node.in_lockstep) and node._outbox is None:
            node.publish_due(ahead=True)
            if node.send_inputs():        # the step's sonar, odometry and setpoint in before its IMU sample
                await_inputs(node, executor, timeout, t_ns, hold=first)
        sent = node.send_prepared() if node._outbox is not None else node.publish_due()
        if first and sent:
            first = False
            hold_for_the_first_answer(node, executor, timeout)
        if lockstep and node.in_lockstep:   # a step without an IMU sample (a dropout, a delay) too
            node.publish_after()          # while the controller computes
            if not sent and node.inputs_awaited:    # a step without an IMU sample: its /clock acknowledged
                await_inputs(node, executor, timeout, t_ns)
            deadline = time.monotonic() + timeout
            if sent:
                poll_command(node, executor, time.monotonic() + command_poll)
            while sent and node.last_command_stamp != node._awaiting and running.up:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    node.get_logger().warning(
                        f"no command answered the IMU sample at t = {t_ns / 1e9:.3f} s within "
                        f"{timeout:g} s: holding the last command, stepping in real time")
                    node.in_lockstep = False
                    node.stats["lockstep_timeouts"] += 1
                    node.stats["silent"] = f"command/motor_speed answering the IMU sample at {t_ns / 1e9:.3f} s"
                    wall0, sim0 = time.monotonic(), t_ns / 1e9
                    break
                executor.spin_once(timeout_sec=remaining)
            if node.in_lockstep:
                wall0, sim0 = time.monotonic(), (t_ns / 1e9) + period
            node._due_at = None
            node.integrate()
            continue
        # Real time. The answer is waited for until shortly before the next sample is due; then
        # the plant steps and the next sample is prepared, so at its time it only has to be sent.
        # (An answer later than that acts from the next step on, as a late command would.)
        target = wall0 + ((t_ns / 1e9) + period - sim0) / real_time_factor
        prepare_by = target - spin - PREPARE_LEAD_S
        if sent:
            if node._answering:
                poll_command(node, executor, min(time.monotonic() + command_poll, prepare_by))
            while (node.last_command_stamp != node._awaiting and running.up
                   and (left := prepare_by - time.monotonic()) > 0):
                executor.spin_once(timeout_sec=left)
        node.publish_after()            # once answered: not competing with the controller
        node.integrate()
        node.publish_due(ahead=True)
        node._due_at = target           # the next sample's place on the wall clock
        serve_until(executor, target, running, spin)
