"""Every test belongs to one layer (markers registered in setup.cfg); `make test-fast` runs the first two.

unit    no ROS graph: the core, the runtimes, offline flights, files, the CLI's checks
node    nodes inside the test process (rclpy, no node process started)
graph   node processes started in a private ROS domain
flight  the whole stack flown (`quad-smc fly` or the three nodes)

ROS 2 is no optional part: a run whose rclpy or rmw cannot start a node stops at once and says why, instead
of passing with the node layers skipped. What a user's machine may lack without harm (tf2_msgs and the actions where no
compiler built them, Chromium, the Dask extra) is skipped with the reason in the run's last lines
(:func:`optional`), and fails under CI=true, where it must be there.
"""
import os
import subprocess
import sys

import pytest

LAYERS = ("unit", "node", "graph", "flight")
# The fast-suite files a further interpreter runs (`make test-pythons`; `make test-pythons-full` runs all of
# it): the plant, the laws, the runtimes, the wire codec, the stack description, the CLI's checks.
SMOKE = ("test_plant.py", "test_controllers.py", "test_runtimes.py", "test_wire.py", "test_stack.py",
         "test_cli_errors.py")
ROS_CHECK = """
import rclpy
rclpy.init(domain_id=230)
node = rclpy.create_node("quad_smc_test_ros_check")
from rclpy.utilities import get_rmw_implementation_identifier
print(get_rmw_implementation_identifier())
node.destroy_node()
rclpy.shutdown()
"""


def pytest_collection_modifyitems(config, items):
    for item in items:
        layers = [m.name for m in item.iter_markers() if m.name in LAYERS]
        if len(set(layers)) != 1:
            raise pytest.UsageError(f"{item.nodeid}: expected exactly one layer marker of {', '.join(LAYERS)}, "
                                    f"got {layers or 'none'}")
        if item.path.name in SMOKE and layers[0] in ("unit", "node"):
            item.add_marker(pytest.mark.smoke)


def pytest_sessionstart(session):
    """rclpy imports, and its rmw starts a node (in a process of its own, once per run: not in each worker)."""
    if hasattr(session.config, "workerinput"):
        return
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    try:
        out = subprocess.run([sys.executable, "-c", ROS_CHECK], capture_output=True, text=True, timeout=120, env=env)
        problem = "" if out.returncode == 0 else (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
    except subprocess.TimeoutExpired:
        problem = "starting a node took more than 120 s"
    if problem:
        pytest.exit(f"ROS 2 is not usable from {sys.executable}: {problem}. The tests need rclpy and "
                    f"rmw_fastrtps_cpp (requirements.txt; `make test` installs them into .venv)", returncode=3)


def optional(what: str, reason: str) -> None:
    """``what`` is missing on this machine, for ``reason``: skipped, with the reason in the summary; under
    CI=true a failure, since CI installs everything."""
    message = f"{what} not available: {reason}"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{message} (under CI=true it must be)")
    pytest.skip(message)


def optional_import(module: str, reason: str):
    """The module, or :func:`optional`'s skip (failure under CI=true) when it does not import."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        optional(module, f"{reason} ({exc})")


def built_interface(module: str):
    """``module`` of an interface package `make` builds into the venv (interfaces/build.py: tf2_msgs where the ROS
    wheels lack it, quad_smc_interfaces); where this machine could not build it (no compiler), :func:`optional`
    with the reason `make` gave."""
    import importlib
    from pathlib import Path
    try:
        return importlib.import_module(module)
    except ImportError:
        why = Path(sys.prefix, ".interfaces-missing")     # interfaces/build.py's MISSING
        optional(module.split(".")[0], why.read_text().strip() if why.exists() else "not built (make builds it)")


def tf2_msgs():
    return built_interface("tf2_msgs.msg")


def quad_smc_actions():
    return built_interface("quad_smc_interfaces.action")
