"""The flight stack on a real ROS 2 install: the nodes `quad-smc fly` starts, as a launch file.

    ros2 launch quad_smc flight.launch.py vehicle:=large rotors:=nonidentical \
        controller:=smc_oc mission:=waypoints

then arm:  ros2 service call /quad/arm std_srvs/srv/SetBool "{data: true}"
The arguments are `fly`'s (vehicle name or path, gains, model, rotors or truth,
seed, controller, mission, plant, ...; `ros2 launch quad_smc flight.launch.py
--show-args` lists them), resolved the same way: both are built from the one
stack description (config/stack.yaml, quad_smc/stack/description.py). For real hardware:
plant:=external starts no simulator and turns use_sim_time off; start your
driver (docs/hardware.md) in the same namespace. With the simulator every
node runs in one process (the `stack` container, docs/composition.md);
processes:=separate starts a process per node. fleet:=pair flies every
vehicle of a fleet file in the fleet's simulator, a controller and a tracker
under each vehicle's name (docs/fleet.md): arm each on /<name>/arm.
"""
import tempfile
from pathlib import Path

from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from quad_smc.stack.description import ARGUMENTS, CONTAINER, StackArgs, container_arguments, describe, write_params


def _nodes(context):
    args = StackArgs.from_strings({name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS})
    nodes, actions = describe(args), []
    if args.one_process:                 # one process, the `stack` container; each node's own values in a file
        folder = Path(tempfile.mkdtemp(prefix="quad-smc-launch-"))
        hosted = [n for n in nodes if not n.observer]
        files = [write_params(folder, node.name, node.params) for node in hosted]
        # No name or namespace here: launch_ros would append them as ROS arguments, which the container
        # would read as its last node's. Each node's namespace is among its own arguments.
        actions.append(Node(package="quad_smc", executable=CONTAINER, output="screen",
                            arguments=container_arguments(hosted, files, args.executor)))
        nodes = [n for n in nodes if n.observer]       # observers: a process each, as below
    return actions + [Node(package="quad_smc", executable=node.executable, name=node.name,
                           namespace=node.namespace, output="screen",
                           parameters=[*map(str, node.params_files), node.params]) for node in nodes]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
