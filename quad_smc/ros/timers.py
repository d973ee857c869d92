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

A node's clock consumers (its ClockTimers, its :class:`NodeTime`, lockstep's
/clock acknowledgement) share one jump callback, :class:`ClockJumps`: rclpy
builds a jump's objects and each consumer read the clock again for every
callback registered, on every ``/clock`` update.
"""
from __future__ import annotations

from rclpy.clock import ClockChange, JumpThreshold
from rclpy.duration import Duration


class ClockJumps:
    """The one jump callback of ``node``'s clock that its consumers share (:meth:`of`): each ``/clock``
    update moves the time kept by rcl's delta and calls ``moved(now_ns, delta_ns)`` of every consumer, in the
    order they were added (as rcl calls its own callbacks); a switch of time source reads the clock and calls
    ``switched(sim_time)``. Made and called on the thread that serves the node (the stack's executors are
    single-threaded), so that no update comes between the first reading and the callback's registration."""

    @staticmethod
    def of(node) -> ClockJumps:
        jumps = getattr(node, "_quad_clock_jumps", None)
        if jumps is None:
            jumps = node._quad_clock_jumps = ClockJumps(node)
        return jumps

    def __init__(self, node):
        self._node, self._clock = node, node.get_clock()
        self.sim_time = self._clock.ros_time_is_active
        self.now_ns = self._clock.now().nanoseconds      # the clock's time at the last update (its jumps kept)
        self._consumers: list[tuple] = []
        self._handle = self._clock.create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True), post_callback=self._on_jump)

    def add(self, moved, switched=None) -> tuple:
        """Call ``moved(now_ns, delta_ns)`` on every change of the clock's time from now on, and ``switched``
        on a switch of time source; the handle for :meth:`remove`."""
        consumer = (moved, switched)
        self._consumers.append(consumer)
        return consumer

    def remove(self, consumer: tuple) -> None:
        """No more calls to ``consumer``; the last one gone, the jump callback is unregistered."""
        if consumer in self._consumers:
            self._consumers.remove(consumer)
        if not self._consumers and self._handle is not None:
            self._handle.unregister()
            self._handle = None
            if getattr(self._node, "_quad_clock_jumps", None) is self:
                del self._node._quad_clock_jumps

    def _on_jump(self, jump) -> None:
        change = jump.clock_change
        if change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            self.now_ns = self._clock.now().nanoseconds
            self.sim_time = change == ClockChange.ROS_TIME_ACTIVATED
            for _, switched in tuple(self._consumers):
                if switched is not None:
                    switched(self.sim_time)
            return
        # rcl's delta: the new time less the one before. Every change comes (thresholds of 1 ns both ways), so
        # the time kept plus it is the clock's time, without reading the clock (an rclpy Time built each time).
        delta = jump.delta.nanoseconds
        self.now_ns = now = self.now_ns + delta
        for moved, _ in tuple(self._consumers):
            moved(now, delta)


class ClockTimer:
    """``callback()`` every ``period_s`` seconds of ``node``'s clock."""

    def __init__(self, node, period_s: float, callback):
        self.node, self.period_s, self.callback = node, period_s, callback
        self.period_ns = int(round(period_s * 1e9))
        self._timer = None
        self._next_ns: int | None = None          # under simulated time: when the callback is due next
        self._jumps = ClockJumps.of(node)
        self._consumer = self._jumps.add(self._moved, self._follow)
        self._follow(self._jumps.sim_time)

    def _follow(self, sim_time: bool) -> None:
        """On simulated time: counted from now on the jumps; on the system clock: an rclpy timer."""
        if sim_time:
            if self._timer is not None:
                self.node.destroy_timer(self._timer)
                self._timer = None
            self._next_ns = self._jumps.now_ns + self.period_ns
        elif self._timer is None:
            self._timer = self.node.create_timer(self.period_s, self.callback)

    def _moved(self, now: int, delta: int) -> None:
        if self._timer is not None or self._next_ns is None:
            return
        if delta < 0:                               # time went back (a replay restarted): count anew
            self._next_ns = now + self.period_ns
        elif now >= self._next_ns:
            # As rcl's timers: once per update however far it jumped, the next due time on the period's grid.
            self._next_ns += self.period_ns * ((now - self._next_ns) // self.period_ns + 1)
            self.callback()

    def destroy(self) -> None:
        self._jumps.remove(self._consumer)
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None


class NodeTime:
    """``node``'s clock read on every sample: ``sim_time`` whether it runs on simulated time, ``now_ns()`` its
    time. Under simulated time the clock moves only when /clock sets it (100 Hz by default, against 500 IMU
    samples a second), so the clock's jumps (:class:`ClockJumps`) keep the time it was set to, and a sample
    reads that instead of asking the clock (an rclpy Time built each time); on the system clock ``now_ns()``
    asks it."""

    def __init__(self, node):
        self._clock = node.get_clock()
        self._jumps = ClockJumps.of(node)
        self._consumer = self._jumps.add(lambda now, delta: None)      # kept registered while this lives

    @property
    def sim_time(self) -> bool:
        return self._jumps.sim_time

    def now_ns(self) -> int:
        jumps = self._jumps
        return jumps.now_ns if jumps.sim_time else self._clock.now().nanoseconds

    def destroy(self) -> None:
        self._jumps.remove(self._consumer)
