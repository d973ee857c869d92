"""The executors a node runs on, alone or with others in one process, behind the calls the loops make.

``events``  ``rclpy.experimental.EventsExecutor``: public API, any number of nodes
``single``  ``rclpy.executors.SingleThreadedExecutor``: public API, any number of nodes

(A third, on private rclpy API, was deleted once it no longer paid: BENCHMARKS.md.)

The simulator's and the test stand's loops call ``spin_once(timeout)`` and
``poll(until, end)``; every executor here takes both, so one loop drives a
node alone or a whole container.

Signals: nodes start rclpy without its signal handlers (:func:`init_rclpy`).
rclpy's handler raises ``KeyboardInterrupt`` wherever the main thread is,
which in a running node is nearly always inside a callback: the
EventsExecutor then logs a FATAL error with a traceback for a plain Ctrl-C.
During start-up SIGINT and SIGTERM interrupt at once; once a loop runs
(:func:`stop_between_callbacks`), the first one asks the executor to shut the
context down as its next task, after the callback running now; a second one
interrupts at once.
"""
from __future__ import annotations

import os
import signal
import time

from quad_sim.config import ConfigError

from ..stack.names import EXECUTORS


def poll_until(serve, until, end: float) -> bool:
    """``serve()`` (take what is ready, without sleeping) until ``until()`` or monotonic ``end``, yielding the
    CPU between rounds; True if ``until()``. For an answer due within a fraction of a millisecond."""
    while not until():
        serve()
        if until():
            return True
        if time.monotonic() >= end:
            return False
        os.sched_yield()
    return True


class PublicExecutor:
    """An rclpy executor holding ``nodes``, with the two calls the stack's loops make."""

    def __init__(self, kind: str, nodes: list, context):
        if kind == "events":
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=context)
        else:
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=context)
        self.context = context
        for node in nodes:
            self.executor.add_node(node)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        self.executor.spin_once(timeout_sec=timeout_sec)

    def spin(self) -> None:
        while self.context.ok():
            self.executor.spin_once(timeout_sec=1.0)

    def poll(self, until, end: float) -> bool:
        """Serve whatever is ready, without sleeping, until ``until()`` or monotonic ``end``; True if ``until()``."""
        return poll_until(lambda: self.executor.spin_once(timeout_sec=0.0), until, end)

    def stop_soon(self) -> None:
        """Shut the context down as the executor's next task (the callback running now finishes first).

        A task, not a guard condition: the EventsExecutor supports none ("Guard conditions not
        supported"). Creating a task wakes a waiting ``spin_once`` on both executors.
        """
        self.executor.create_task(self.context.try_shutdown)

    def shutdown(self) -> None:
        self.executor.shutdown()


def make_executor(kind: str, nodes: list) -> PublicExecutor:
    """The executor ``kind`` (one of EXECUTORS) for ``nodes``; another kind raises ConfigError (a node exits
    with status 2 and the message)."""
    if kind not in EXECUTORS:
        raise ConfigError(f"executor '{kind}': expected one of {', '.join(EXECUTORS)}")
    return PublicExecutor(kind, nodes, nodes[0].context)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def init_rclpy(args=None, **kwargs) -> None:
    """``rclpy.init`` without rclpy's signal handlers; until a loop runs, SIGINT and SIGTERM interrupt at
    once (KeyboardInterrupt: a node still starting stops where it is)."""
    from rclpy.signals import SignalHandlerOptions
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    import rclpy
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO, **kwargs)


def stop_between_callbacks(executor) -> None:
    """From now on the first SIGINT or SIGTERM shuts the context down as ``executor``'s next task, so no
    callback is cut short (the loops end when the context does); a second one interrupts at once."""
    def request(signum, frame):
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _interrupt)
        executor.stop_soon()
    signal.signal(signal.SIGINT, request)
    signal.signal(signal.SIGTERM, request)


def own_executor(node) -> PublicExecutor:
    """The executor ``node``'s ``executor`` parameter names, holding it alone, stopped by a signal between
    callbacks."""
    executor = make_executor(node.params["executor"], [node])
    stop_between_callbacks(executor)
    return executor


def spin_alone(node) -> None:
    """Run ``node`` alone until shutdown, on the executor its ``executor`` parameter names: its
    own loop when it has one (``drive(executor)``: the simulator, the test stand), else the executor spins."""
    executor = own_executor(node)
    try:
        if hasattr(node, "drive"):
            node.drive(executor)
        else:
            executor.spin()
    finally:
        executor.shutdown()
