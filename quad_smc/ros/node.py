"""A node from a schema: its parameters with descriptors, its `--help`, and its `main()`.

Nodes declare their parameters from the same :class:`~quad_sim.config.Param`
schema the offline tools validate against, with descriptors (type, range,
description). A bad value at start-up makes the node exit with status 2 and a
message naming the parameter; a bad value set at run time is refused with the
reason and the old value stays.
"""
from __future__ import annotations

import cProfile
import os
import sys
from contextlib import contextmanager
from typing import Callable, Iterable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from quad_sim.config import ConfigError, Param, check_yaml

from .executors import init_rclpy, spin_alone
from .realtime import RealTimeHold, settle_for_real_time

_TYPES = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
          "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
          "float[]": ParameterType.PARAMETER_DOUBLE_ARRAY, "int[]": ParameterType.PARAMETER_INTEGER_ARRAY,
          "str[]": ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(p: Param, read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(name=p.name, type=_TYPES[p.kind], description=p.description,
                            additional_constraints=f"expected {p.expected()}", read_only=read_only)
    if p.kind == "float" and p.low is not None and p.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(p.high))]
    if p.kind == "int" and p.low is not None and p.high is not None:
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
    return d


def _ros_value(p: Param, value):
    """A schema default in the type ROS expects (ints as floats for double parameters)."""
    if p.kind == "float":
        return float(value)
    if p.kind == "float[]":
        return [float(v) for v in value]
    return value


class SchemaParameters:
    """Declares a schema on a node, reads it back validated, and guards run-time sets."""

    def __init__(self, node: Node, schema: Iterable[Param], defaults: dict | None = None,
                 read_only: Iterable[str] = (), on_change: Callable[[dict], None] | None = None,
                 cross_check: Callable[[dict], None] | None = None):
        self.node, self.schema = node, {p.name: p for p in schema}
        self.on_change, self.cross_check = on_change, cross_check
        defaults = defaults or {}
        for p in self.schema.values():
            default = defaults.get(p.name, p.default)
            try:
                # No default, or an empty list (which says nothing of its type): declared by type, so a
                # value from a params file or `-p` is taken; still none is an error below.
                value = None if default is None else _ros_value(p, default)
                if value is None or value == []:
                    value = Parameter.Type(_TYPES[p.kind])
                node.declare_parameter(p.name, value, descriptor(p, p.name in read_only))
            except Exception as exc:  # noqa: BLE001 - rclpy raises several types for a bad override
                raise ConfigError(f"parameter '{p.name}': expected {p.expected()} ({exc})") from None
        self.values = {}
        for name, p in self.schema.items():
            try:
                value = node.get_parameter(name).value
            except ParameterUninitializedException:     # declared by type only (an empty-list default)
                value = None
            if value is None:
                value = defaults.get(name, self.schema[name].default)
            if value is None:
                raise ConfigError(f"parameter '{name}' has no default and was not given (a params file or "
                                  f"-p {name}:=VALUE): expected {p.expected()}")
            try:
                self.values[name] = p.check(list(value) if isinstance(value, (list, tuple)) or
                                            type(value).__name__ == "array" else value)
            except ConfigError as exc:
                raise ConfigError(str(exc)) from None
        if cross_check:
            cross_check(self.values)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name):
        return self.values[name]

    def _on_set(self, params) -> SetParametersResult:
        new = dict(self.values)
        for param in params:
            p = self.schema.get(param.name)
            if p is None:
                continue          # use_sim_time and other ROS-owned parameters
            value = param.value
            if hasattr(value, "tolist"):
                value = value.tolist()
            try:
                new[param.name] = p.check(list(value) if isinstance(value, tuple) else value)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=f"{exc}; kept {self.values[param.name]!r}")
        try:
            if self.cross_check:
                self.cross_check(new)
            if self.on_change:
                self.on_change(new)
        except (ConfigError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=f"{exc}; old values kept")
        self.values = new
        return SetParametersResult(successful=True)


def print_help(name: str, description: str, schema: Iterable[Param], topics: str) -> None:
    print(f"usage: ros2 run quad_smc {name} [--ros-args --params-file FILE -p NAME:=VALUE -r __ns:=/quad]\n")
    print(description.strip() + "\n")
    print(topics.strip() + "\n")
    print("parameters:")
    for p in schema:
        default = "" if p.default is None else f" (default: {p.default})"
        print(f"  {p.name:<34} {p.kind:<8} {p.description}{default}")
        print(f"  {'':<34} {'':<8} expected {p.expected()}")
    print("\nFull contract: docs/interfaces.md")


def check_params_files(args: list[str]) -> None:
    """Every ``--params-file`` of ``args`` read as YAML: rcl would only say "failed to parse", this names the
    file and the line (ConfigError)."""
    for i, arg in enumerate(args[:-1]):
        if arg == "--params-file":
            check_yaml(args[i + 1])


@contextmanager
def profiled(name: str):
    """cProfile around the block when QUAD_SMC_PROFILE names a directory: ``<name>.prof`` written there."""
    profile_dir = os.environ.get("QUAD_SMC_PROFILE")
    if not profile_dir:
        yield
        return
    profiler = cProfile.Profile()
    profiler.enable()
    try:
        yield
    finally:
        profiler.disable()
        profiler.dump_stats(os.path.join(profile_dir, f"{name}.prof"))


def stopping_is_not_an_error(unraisable, _default=sys.unraisablehook) -> None:
    """Ctrl-C that lands in a finalizer or a weakref callback (numba's type cache has them) cannot be raised
    there, and Python would print it as an ignored exception: the node is stopping anyway (rclpy shuts its
    context down on the signal), so only other unraisable exceptions are reported."""
    if not isinstance(unraisable.exc_value, KeyboardInterrupt):
        _default(unraisable)


def run_node(name: str, make_node: Callable[[], Node], help_text: tuple[str, Iterable[Param], str],
             spin: Callable[[Node], None] | None = None, argv: list[str] | None = None) -> int:
    """init / create / spin / finally shutdown, with user errors as one line and exit status 2."""
    argv = sys.argv if argv is None else argv
    own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in own or "--help" in own:
        try:
            print_help(name, *help_text)
        except BrokenPipeError:       # `--help | head`
            pass
        return 0
    node = None
    try:
        check_params_files(argv)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    init_rclpy(argv)
    sys.unraisablehook = stopping_is_not_an_error
    try:
        node = make_node()
        settle_for_real_time()
        if isinstance(getattr(node, "real_time", None), RealTimeHold):
            node.real_time.raise_priority()          # after start-up's compiling, before the loop
        with profiled(name):
            (spin or spin_alone)(node)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        # A signal shuts the context down under a loop's wait or publish: rcl then reports an invalid
        # context. That is a clean shutdown; anything else is a real error.
        if node.context.ok() if node is not None else rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
