"""A lean single-threaded executor for one node: reused wait sets and plain calls (``executor: lean``).

rclpy's ``SingleThreadedExecutor`` rebuilds a wait set, enters a context manager
per entity and wraps every callback in a coroutine task on each ``spin_once``;
with a timeout it also creates and destroys a timer. At 500 Hz that is most of
a control node's CPU. This executor gathers the node's entities once (again
when their number changes), keeps its ``rcl`` wait sets, and calls callbacks
directly. It reaches past rclpy's public API (``rclpy.impl``, ``_rclpy``
wait sets, guard conditions): BENCHMARKS.md has what that buys.

``spin_once`` blocks on one wait set: subscriptions, timers, clients, guard
conditions; the middleware's wait costs time per entity it watches. So the
rest is polled: services are taken directly (no wait) once per
``SLOW_PERIOD_S`` of wall time, so a request waits at most that much longer;
waitables (the QoS event handlers: incompatible-QoS warnings) go through a wait
of 0 once per ``EVENTS_PERIOD_S``. ROS-time timers work under ``use_sim_time``
(rcl wakes the wait on a ``/clock`` jump). Callbacks must be plain functions
(no coroutines); one node per executor.

``lazy_topics`` names subscriptions that are not waited on but drained,
before anything else, whenever the executor wakes (a message, a timer, or the
service period): the position tracker takes ``/clock`` so, as its node clock
only needs to be current when odometry comes.

    executor = LeanExecutor(node)      # LeanExecutor(node, lazy_topics=("/clock",))
    executor.spin()                    # until the context shuts down
    executor.spin_once(timeout_sec)    # wait once, run everything ready

Its SIGINT guard condition wakes its wait for :meth:`stop_soon` (the nodes'
signals, executors.stop_between_callbacks) and, where rclpy's own signal
handlers are installed, on SIGINT. It outlives ``shutdown``: rclpy's signal thread walks
the list of registered guards without a lock, and unregistering one frees that
list, so a node that stops on a signal and unregisters at once could free the
list under it. The guards of shut-down executors are released at exit, after
rclpy's signal thread has been stopped.
"""
from __future__ import annotations

import atexit
import time

from .lean_guard import lean_refusal, poll_until

if lean_refusal():          # private calls of one rclpy line: refused on any other, with what to use instead
    raise ImportError(lean_refusal())

from rclpy.exceptions import InvalidHandle  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.signals import SignalHandlerGuardCondition, uninstall_signal_handlers  # noqa: E402
from rclpy.subscription import Subscription  # noqa: E402

SLOW_PERIOD_S = 0.01       # services are served at least this often [s, wall]
EVENTS_PERIOD_S = 0.5      # waitables (QoS events) at least this often [s, wall]


class _SigintGuard(SignalHandlerGuardCondition):
    """rclpy's SIGINT guard condition, without its complaint at collection when it was never made.

    Interrupted at start-up, rclpy shuts the context down, and making the guard condition then fails
    inside its ``__init__``; the half-made object's ``__del__`` would print a traceback at exit.
    """

    def __del__(self):
        if hasattr(self, "_GuardCondition__gc"):
            super().__del__()


_RETIRED_GUARDS: list[_SigintGuard] = []     # the SIGINT guards of shut-down executors, released at exit


@atexit.register
def _release_retired_guards() -> None:
    if not _RETIRED_GUARDS:
        return
    uninstall_signal_handlers()        # joins rclpy's signal thread: nothing walks the guard list after this
    while _RETIRED_GUARDS:
        try:
            _RETIRED_GUARDS.pop().destroy()
        except Exception:  # noqa: BLE001 - at exit, a guard rclpy has released already
            pass


def _finish(coroutine) -> None:
    """Run a coroutine that never really waits (the bodies of rclpy's waitables)."""
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()
    raise RuntimeError("LeanExecutor runs plain callbacks only; a callback awaited something")


def _take(subscription, plain: bool) -> bool:
    """Take one message and run the callback on it (``plain``: the callback wants the message only)."""
    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return False
    if plain:
        subscription.callback(taken[0])
    else:
        subscription.callback(*taken)
    return True


class LeanExecutor:
    def __init__(self, node: Node, lazy_topics: tuple[str, ...] = ()):
        self.node = node
        self.lazy_topics = tuple(lazy_topics)
        self.context = node.context
        try:
            self._sigint = _SigintGuard(self.context)
        except Exception:  # noqa: BLE001 - rcl's error for a context already shut down
            if self.context.ok():
                raise
            raise ExternalShutdownException() from None      # a signal during start-up: a clean stop
        self._next_slow = self._next_events = 0.0
        self._stop_requested = False
        self._refresh()

    def _counts(self) -> tuple:
        n = self.node
        return tuple(len(list(e)) for e in (n.subscriptions, n.timers, n.services, n.clients, n.guards,
                                             n.waitables))

    def _refresh(self) -> None:
        n = self.node
        subs = list(n.subscriptions)
        self.subs = [s for s in subs if s.topic_name not in self.lazy_topics]
        self.lazy = [(s, s._callback_type is Subscription.CallbackType.MessageOnly) for s in subs
                     if s.topic_name in self.lazy_topics]
        self.timers, self.services = list(n.timers), list(n.services)
        self.clients, self.guards, self.waitables = list(n.clients), list(n.guards), list(n.waitables)
        self._key = self._counts()
        self._plain = [s._callback_type is Subscription.CallbackType.MessageOnly for s in self.subs]
        ctx = self.context.handle
        self.hot = _rclpy.WaitSet(len(self.subs), len(self.guards) + 1, len(self.timers), len(self.clients), 0, 0,
                                  ctx)
        sizes = [0, 0, 0, 0, 0, 0]          # subs, guards, timers, clients, services, events
        for w in self.waitables:
            c = w.get_num_entities()
            for i, k in enumerate((c.num_subscriptions, c.num_guard_conditions, c.num_timers, c.num_clients,
                                   c.num_services, c.num_events)):
                sizes[i] += k
        self.events = _rclpy.WaitSet(*sizes, ctx) if self.waitables else None

    def spin(self) -> None:
        while self.context.ok():
            self.spin_once(1.0)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and run every callback that is ready."""
        now = time.monotonic()
        if now >= self._next_slow:
            self._next_slow = now + SLOW_PERIOD_S
            self._serve_slow()
        until_slow = max(self._next_slow - now, 0.0)           # wake for it when idle
        if timeout_sec is None or timeout_sec < 0 or timeout_sec > until_slow:
            timeout_sec = until_slow
        ws = self.hot
        ws.clear_entities()
        try:
            for s in self.subs:
                ws.add_subscription(s.handle)
            for t in self.timers:
                ws.add_timer(t.handle)
            for c in self.clients:
                ws.add_client(c.handle)
            for g in self.guards:
                ws.add_guard_condition(g.handle)
            ws.add_guard_condition(self._sigint.handle)
        except InvalidHandle:          # an entity destroyed meanwhile
            self._refresh()
            return
        ws.wait(int(timeout_sec * 1e9))
        self._stop_if_requested()
        if not self.context.ok():
            raise ExternalShutdownException()
        for sub, plain in self.lazy:
            while _take(sub, plain):
                pass
        self._run_timers(ws)
        self._run_subscriptions(ws)
        self._run_clients(ws)
        if self.guards:
            ready = ws.get_ready_entities("guard_condition")
            for g in self.guards:
                if g.handle.pointer in ready and g.callback is not None:
                    g.callback()

    def poll(self, until, end: float, subscriptions=None) -> bool:
        """Busy-take ``subscriptions`` (default: all, in order) until ``until()`` or monotonic ``end``.

        For a message due within a fraction of a millisecond: taking in a loop, yielding the CPU
        between rounds, is cheaper than a wait that puts the thread to sleep and has the middleware
        wake it. Timers and services wait meanwhile, so keep the window short. True if ``until()``.
        """
        if subscriptions is None:      # the lazy ones first, as in spin_once
            subs = self.lazy + list(zip(self.subs, self._plain))
        else:
            subs = [(s, s._callback_type is Subscription.CallbackType.MessageOnly) for s in subscriptions]
        def take_all() -> None:
            self._stop_if_requested()
            for s, plain in subs:
                _take(s, plain)
        return poll_until(take_all, until, end)

    def stop_soon(self) -> None:
        """Shut the context down before the next callbacks run (executors.stop_between_callbacks); wakes a
        waiting ``spin_once``."""
        self._stop_requested = True
        if self._sigint is not None:
            self._sigint.trigger()

    def _stop_if_requested(self) -> None:
        if self._stop_requested:
            self.context.try_shutdown()
            raise ExternalShutdownException()

    # ------------------------------------------------------------ the entities
    def _run_timers(self, ws) -> None:
        ready = ws.get_ready_entities("timer")
        if ready:
            for t in self.timers:
                if t.handle.pointer in ready and t.handle.is_timer_ready():
                    t.handle.call_timer()
                    t.callback()

    def _run_subscriptions(self, ws) -> None:
        ready = ws.get_ready_entities("subscription")
        if ready:
            for s, plain in zip(self.subs, self._plain):
                if s.handle.pointer in ready:
                    _take(s, plain)

    def _run_clients(self, ws) -> None:
        ready = ws.get_ready_entities("client")
        if ready:
            for c in self.clients:
                if c.handle.pointer in ready:
                    header, response = c.handle.take_response(c.srv_type.Response)
                    if header is not None:
                        try:
                            future = c.get_pending_request(header.request_id.sequence_number)
                        except KeyError:
                            continue     # cancelled
                        future.set_result(response)

    def _serve_slow(self) -> None:
        """Services taken directly, new entities picked up; waitables less often, through a wait of 0."""
        if self._counts() != self._key:
            self._refresh()
        try:
            for s in self.services:
                request, header = s.handle.service_take_request(s.srv_type.Request)
                if header is not None:
                    s.send_response(s.callback(request, s.srv_type.Response()), header)
        except InvalidHandle:          # a service destroyed meanwhile
            self._refresh()
            return
        now = time.monotonic()
        if self.events is None or now < self._next_events:
            return
        self._next_events = now + EVENTS_PERIOD_S
        ws = self.events
        ws.clear_entities()
        try:
            for w in self.waitables:
                w.add_to_wait_set(ws)
        except InvalidHandle:
            self._refresh()
            return
        ws.wait(0)
        for w in self.waitables:
            if w.is_ready(ws):
                _finish(w.execute(w.take_data()))

    def shutdown(self) -> None:
        """Release the wait sets, before the node's entities go; retire the signal guard (module docstring)."""
        for ws in (self.hot, self.events):
            if ws is not None:
                ws.clear_entities()
                ws.destroy_when_not_in_use()
        if self._sigint is not None:
            _RETIRED_GUARDS.append(self._sigint)
            self._sigint = None
