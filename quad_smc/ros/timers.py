"""Periodic callbacks on a node's clock that cost nothing between ``/clock`` updates under simulated time.

On the system clock :class:`ClockTimer` is an rclpy timer. Under simulated time
(``use_sim_time``; the node clock moves only when ``/clock`` comes) it runs from
the node clock's jump callback instead: at the first update at or past each
due time, which is when an rclpy timer on that clock runs too. On the
EventsExecutor every ``/clock`` update of a clock that has timers queues an
update of its timers, served like a callback of its own, and wakes the
executor's timer thread; in lockstep that costs more than the timers' own work
(``bench/floor.py --without timers``, BENCHMARKS.md). The callback runs on the
executor's thread in both cases, from within the ``/clock`` callback under
simulated time. A switch of time source at run time (``use_sim_time`` set) moves
the timer between the two.
"""
from __future__ import annotations

from rclpy.clock import ClockChange, JumpThreshold
from rclpy.duration import Duration


class ClockTimer:
    """``callback()`` every ``period_s`` seconds of ``node``'s clock."""

    def __init__(self, node, period_s: float, callback):
        self.node, self.period_s, self.callback = node, period_s, callback
        self.period_ns = int(round(period_s * 1e9))
        self._timer = None
        self._next_ns: int | None = None          # under simulated time: when the callback is due next
        clock = node.get_clock()
        self._jumps = clock.create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True), post_callback=self._on_jump)
        self._follow(clock.ros_time_is_active)

    def _follow(self, sim_time: bool) -> None:
        """On simulated time: counted from now on the jumps; on the system clock: an rclpy timer."""
        if sim_time:
            if self._timer is not None:
                self.node.destroy_timer(self._timer)
                self._timer = None
            self._next_ns = self.node.get_clock().now().nanoseconds + self.period_ns
        elif self._timer is None:
            self._timer = self.node.create_timer(self.period_s, self.callback)

    def _on_jump(self, jump) -> None:
        change = jump.clock_change
        if change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            self._follow(change == ClockChange.ROS_TIME_ACTIVATED)
            return
        if self._timer is not None or self._next_ns is None:
            return
        now = self.node.get_clock().now().nanoseconds
        if jump.delta.nanoseconds < 0:              # time went back (a replay restarted): count anew
            self._next_ns = now + self.period_ns
        elif now >= self._next_ns:
            # As rcl's timers: once per update however far it jumped, the next due time on the period's grid.
            self._next_ns += self.period_ns * ((now - self._next_ns) // self.period_ns + 1)
            self.callback()

    def destroy(self) -> None:
        self._jumps.unregister()
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None


class NodeTime:
    """``node``'s clock read on every sample: ``sim_time`` whether it runs on simulated time, ``now_ns()`` its
    time. Under simulated time the clock moves only when /clock sets it (100 Hz by default, against 500 IMU
    samples a second), so a jump callback keeps the time it was set to, and a sample reads that instead of
    asking the clock (an rclpy Time built each time); on the system clock ``now_ns()`` asks it."""

    def __init__(self, node):
        self._clock = clock = node.get_clock()
        self.sim_time = clock.ros_time_is_active
        self._now_ns = clock.now().nanoseconds
        self._jumps = clock.create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True), post_callback=self._on_jump)

    def _on_jump(self, jump) -> None:
        if jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            self.sim_time = jump.clock_change == ClockChange.ROS_TIME_ACTIVATED
            self._now_ns = self._clock.now().nanoseconds
        else:                       # rcl's delta: the new time less the one before, in ns (every change comes)
            self._now_ns += jump.delta.nanoseconds

    def now_ns(self) -> int:
        return self._now_ns if self.sim_time else self._clock.now().nanoseconds

    def destroy(self) -> None:
        self._jumps.unregister()
