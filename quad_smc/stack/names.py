"""The names the stack is built of, said once: node executables, container, executors, controllers, actions.

``setup.py`` reads :data:`NODES` (as text, without importing the package) for the ``ros2 run`` entry points;
the ``stack`` container hosts what :data:`HOSTED` names; ``config/stack.yaml`` picks from them.
"""
from ..control.laws import CONTROLLERS

# executable -> the node's class in quad_smc/nodes/<executable>.py
NODES = {
    "simulator": "Simulator",
    "attitude_controller": "AttitudeController",
    "position_tracker": "PositionTrackerNode",
    "recorder": "Recorder",
    "visualizer": "Visualizer",
    "param_identifier": "ParamIdentifier",
    "test_stand": "TestStandNode",
    "player": "Player",
    "fleet_simulator": "FleetSimulator",
}
NOT_HOSTED = {"player": "it paces its playback with its own sleeps: run it alone (ros2 run quad_smc player)"}
HOSTED = {name: cls for name, cls in NODES.items() if name not in NOT_HOSTED}
CONTAINER = "stack"                     # the container's executable (quad_smc/nodes/container.py)
EXECUTORS = ("events", "single")
# the position tracker's action servers (below its namespace) -> their type in quad_smc_interfaces.action
ACTIONS = {"takeoff": "Takeoff", "goto": "GoTo", "follow_path": "FollowPath", "land": "Land"}
PROCESSES = ("auto", "one", "separate")

__all__ = ["ACTIONS", "CONTAINER", "CONTROLLERS", "EXECUTORS", "HOSTED", "NODES", "NOT_HOSTED", "PROCESSES"]


def node_module(executable: str) -> str:
    """The module whose ``main`` is ``executable`` (the container's is ``container``)."""
    return f"quad_smc.nodes.{'container' if executable == CONTAINER else executable}"
