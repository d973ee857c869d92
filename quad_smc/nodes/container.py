"""Several of the package's nodes in one process, on one executor: `ros2 run quad_smc stack`.

    ros2 run quad_smc stack [--executor events|single] \\
        simulator --ros-args -r __ns:=/quad --params-file sim.yaml -- \\
        attitude_controller --ros-args -r __ns:=/quad --params-file gains.yaml -p use_sim_time:=true

Each node is still its own ``Node``: its own name, namespace, parameters and
parameter files (its ``--ros-args``, as `ros2 run` would give them to it alone),
its topics and services visible to every other process. In one process the
middleware hands a message from publisher to subscriber inside the publish
call, without a transport: the lockstep loop runs several times faster
(BENCHMARKS.md). The simulator (or the test stand), when hosted, drives the
loop on the shared executor; otherwise the executor spins.

A node that raises stops the container: it logs which node failed and why, and
exits with status 1 (2 for a bad argument or parameter), so a supervisor or
`quad-smc fly` sees it; the simulator's command watchdog then stops the motors
of a plant in another process.

Node modules are imported by name, only those asked for: a container of the
controller and the tracker never loads the plant.
"""
from __future__ import annotations

import importlib
import sys
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException

from quad_sim.config import ConfigError

from ..ros.executors import init_rclpy, make_executor, stop_between_callbacks
from ..ros.node import check_params_files, profiled, stopping_is_not_an_error
from ..ros.realtime import settle_for_real_time
from ..stack.names import EXECUTORS, HOSTED, NOT_HOSTED, node_module

DEFAULT_EXECUTOR = "events"
USAGE = ("usage: ros2 run quad_smc stack [--executor events|single] NODE [--ros-args ...] "
         "[-- NODE [--ros-args ...]] ...")


class UsageError(ValueError):
    pass


def parse(argv: list[str]) -> tuple[str, list[tuple[str, list[str]]]]:
    """(executor, [(executable, its arguments)]) from the container's command line."""
    args, executor = list(argv), DEFAULT_EXECUTOR
    while args and args[0].startswith("--executor"):
        option = args.pop(0)
        if "=" in option:
            executor = option.split("=", 1)[1]
        elif args:
            executor = args.pop(0)
        else:
            raise UsageError("--executor: expected one of " + ", ".join(EXECUTORS))
    if executor not in EXECUTORS:
        raise UsageError(f"--executor '{executor}': expected one of {', '.join(EXECUTORS)}")
    groups, current = [], []
    for arg in args + ["--"]:
        if arg == "--":
            if current:
                groups.append(current)
            current = []
        else:
            current.append(arg)
    if not groups:
        raise UsageError("no node given")
    nodes = []
    for name, *rest in groups:
        if name in NOT_HOSTED:
            raise UsageError(f"node '{name}' is not hosted in a container: {NOT_HOSTED[name]}")
        if name not in HOSTED:
            raise UsageError(f"unknown node '{name}': expected one of {', '.join(HOSTED)}")
        if rest and rest[0] != "--ros-args":
            raise UsageError(f"{name}: expected --ros-args before its arguments, got {rest[0]!r}")
        check_params_files(rest)
        nodes.append((name, rest))
    return executor, nodes


def failed_node(exc: BaseException, nodes: list):
    """The innermost hosted node on the traceback of ``exc`` (the one whose callback raised), else None."""
    found = None
    for frame, _ in traceback.walk_tb(exc.__traceback__):
        candidate = frame.f_locals.get("self")
        if any(candidate is n for n in nodes):
            found = candidate
    return found


def host(executor_kind: str, specs: list[tuple[str, list[str]]], context) -> int:
    """Build the nodes, spin them together, tear them down; the exit status."""
    nodes = []
    try:
        for name, ros_args in specs:
            module, cls = node_module(name), HOSTED[name]
            try:
                nodes.append(getattr(importlib.import_module(module), cls)(
                    context=context, cli_args=ros_args or None, use_global_arguments=False))
            except ConfigError as exc:
                print(f"stack: {name}: error: {exc}", file=sys.stderr)
                return 2
        drivers = [n for n in nodes if hasattr(n, "drive")]
        if len(drivers) > 1:
            names = " and ".join(n.get_name() for n in drivers)
            print(f"stack: error: {names} both drive their loop: host them in separate processes", file=sys.stderr)
            return 2
        executor = make_executor(executor_kind, nodes)
        stop_between_callbacks(executor)
        settle_for_real_time()
        holds = [n.real_time for n in nodes if hasattr(n, "real_time")]
        if holds:              # one thread for all: the highest priority any of them asks for
            max(holds, key=lambda h: h.thread_priority).raise_priority()
        names = ", ".join(n.get_fully_qualified_name() for n in nodes)
        nodes[0].get_logger().info(f"container: {names} on the {executor_kind} executor")
        try:
            with profiled("stack"):
                if drivers:
                    drivers[0].drive(executor)
                else:
                    executor.spin()
        finally:
            executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - any node's error ends the container, named
        if not context.ok():
            return 0          # a signal shut the context down under a wait or a publish: a clean stop
        node = failed_node(exc, nodes)
        who = node.get_fully_qualified_name() if node is not None else "the container"
        print(f"stack: node {who} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        traceback.print_exception(exc, file=sys.stderr)
        return 1
    finally:
        for node in reversed(nodes):
            node.destroy_node()
    return 0


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    if "-h" in argv[1:2] or "--help" in argv[1:2]:
        try:
            print(USAGE + "\n\nexample:\n" + __doc__.split("\n\n", 1)[1].split("\n\nNode modules")[0])
            print(f"\nexecutors: {', '.join(EXECUTORS)} (default {DEFAULT_EXECUTOR})")
            print(f"nodes: {', '.join(HOSTED)}\nFull contract: docs/composition.md")
        except BrokenPipeError:       # `--help | head`
            pass
        return 0
    try:
        executor, specs = parse(argv[1:])
    except UsageError as exc:
        print(f"stack: error: {exc}\n{USAGE}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"stack: error: {exc}", file=sys.stderr)
        return 2
    init_rclpy([argv[0]])               # no global ROS arguments: each node has its own
    sys.unraisablehook = stopping_is_not_an_error
    try:
        return host(executor, specs, rclpy.get_default_context())
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
