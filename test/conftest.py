"""Every test belongs to one layer (markers registered in setup.cfg); `make test-fast` runs the first two.

unit    no ROS graph: the core, the runtimes, offline flights, files, the CLI's checks
node    nodes inside the test process (rclpy, no node process started)
graph   node processes started in a private ROS domain
flight  the whole stack flown (`quad-smc fly` or the three nodes)
"""
import pytest

LAYERS = ("unit", "node", "graph", "flight")


def pytest_collection_modifyitems(config, items):
    for item in items:
        layers = [m.name for m in item.iter_markers() if m.name in LAYERS]
        if len(set(layers)) != 1:
            raise pytest.UsageError(f"{item.nodeid}: expected exactly one layer marker of {', '.join(LAYERS)}, "
                                    f"got {layers or 'none'}")
