"""The flight stack on a real ROS 2 install: what `quad-smc fly` starts, as a launch file.

    ros2 launch quad_smc flight.launch.py vehicle:=large rotors:=nonidentical \
        controller:=smc_oc mission:=waypoints

then arm:  ros2 service call /quad/arm std_srvs/srv/SetBool "{data: true}"
For real hardware: plant:=external starts no simulator and turns use_sim_time
off; start your driver (docs/hardware.md) in the same namespace.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from quad_sim.vehicle import load_vehicle
from quad_smc.gains import gains_file

ARGS = {
    "vehicle": ("large", "vehicle file: large, small, micro, heavy or a path"),
    "rotors": ("nonidentical", "the simulator's rotor set"),
    "controller": ("smc_oc", "pid, smc, adaptive_smc or smc_oc"),
    "mission": ("hover", "hover or waypoints"),
    "namespace": ("quad", "namespace of the vehicle"),
    "plant": ("sim", "sim (the simulator) or external (a hardware driver started on its own)"),
}


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGS}
    share = get_package_share_directory("quad_smc")
    config = os.path.join(share, "config")
    sim_time = arg["plant"] == "sim"
    nodes = [
        Node(package="quad_smc", executable="attitude_controller", name="attitude_controller",
             namespace=arg["namespace"], output="screen",
             parameters=[str(gains_file(load_vehicle(arg["vehicle"]).name)),
                         {"vehicle": arg["vehicle"], "controller": arg["controller"], "use_sim_time": sim_time}]),
        Node(package="quad_smc", executable="position_tracker", name="position_tracker",
             namespace=arg["namespace"], output="screen",
             parameters=[os.path.join(config, "tracker.yaml"),
                         {"mission": arg["mission"], "use_sim_time": sim_time}]),
    ]
    if arg["plant"] == "sim":
        nodes.insert(0, Node(package="quad_smc", executable="simulator", name="simulator",
                             namespace=arg["namespace"], output="screen",
                             parameters=[os.path.join(config, "simulator.yaml"),
                                         {"vehicle": arg["vehicle"], "rotor_set": arg["rotors"]}]))
    return nodes


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, (default, text) in ARGS.items()] + [OpaqueFunction(function=_nodes)])
