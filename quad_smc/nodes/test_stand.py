"""`test_stand`: the simulated thrust stand as a ROS 2 node. It owns /clock.

The vehicle's rotors, held fixed, swept one at a time through the speed
schedule (:class:`quad_sim.test_stand.TestStand`), as a real stand with a load
cell and a power module logs them: per sample of the rotor under test, its
speed, its thrust and reaction torque, and the electrical power. Paced at
``real_time_factor`` on the wall clock; ``param_identifier`` fits the samples.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, JointState

from quad_sim.config import Param
from quad_sim.runtime import PLANT_SCHEMA, TEST_STAND_SCHEMA
from quad_sim.test_stand import TestStand
from quad_sim.vehicle import load_vehicle

from ..ros.messages import stamp
from ..ros.node import SchemaParameters, run_node
from ..ros.pacing import Running, serve_until
from ..ros.qos import CLOCK_QOS
from ..rotors.identification import load_rotor_model
from ..stack.parameters import EXECUTOR

# The simulator's vehicle, rotor and seed parameters (one definition of their types and ranges), said of a stand.
_PLANT = {p.name: p for p in PLANT_SCHEMA}
SCHEMA = (
    _PLANT["vehicle"],
    replace(_PLANT["rotor_set"], description="the rotors on the stand: a rotor set of the vehicle file"),
    replace(_PLANT["truth_file"], description="identified-coefficients YAML to put on the stand instead of rotor_set"),
    replace(_PLANT["seed"], description="seed of the instruments' noise (same seed, same log)"),
    Param("sample_period", "float", 0.002, "step of the stand's time [s]", low=0.0001, high=0.1),
    Param("real_time_factor", "float", 1.0, "pace on the wall clock (1 = real time)", low=0.01, high=100.0),
    Param("publish_clock", "bool", True, "publish /clock (the stand's time)"),
    EXECUTOR,
) + TEST_STAND_SCHEMA

TOPICS = """topics (relative to the node's namespace, default /quad), per sample of the rotor under test:
  publishes  test_stand/rotor_speed sensor_msgs/JointState      name rotor_i, velocity [rad/s]
             test_stand/wrench      geometry_msgs/WrenchStamped frame rotor_i, force.z thrust [N], torque.z [N m]
             test_stand/power       sensor_msgs/BatteryState    frame rotor_i, voltage [V], current [A]
             /clock                 rosgraph_msgs/Clock         every sample_period"""


class TestStandNode(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("test_stand", **options)
        self.params = p = SchemaParameters(self, SCHEMA, read_only=tuple(x.name for x in SCHEMA))
        vehicle = load_vehicle(p["vehicle"])
        rotors = load_rotor_model(p["truth_file"]) if p["truth_file"] else vehicle.rotor_set(p["rotor_set"])
        self.stand = TestStand(vehicle, rotors, {k[len("test_stand."):]: v for k, v in p.values.items()
                                                 if k.startswith("test_stand.")}, np.random.default_rng(p["seed"]))
        self.speed_pub = self.create_publisher(JointState, "test_stand/rotor_speed", 100)
        self.wrench_pub = self.create_publisher(WrenchStamped, "test_stand/wrench", 100)
        self.power_pub = self.create_publisher(BatteryState, "test_stand/power", 100)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if p["publish_clock"] else None
        self.get_logger().info(f"test stand: vehicle '{vehicle.name}', rotors '{p['truth_file'] or p['rotor_set']}', "
                               f"{len(self.stand.p['speeds'])} speeds per rotor, {self.stand.duration:g} s of sweep")

    def drive(self, executor) -> None:
        """Sweep at ``real_time_factor``, serving callbacks between samples; keeps /clock going once done."""
        p, stand = self.params, self.stand
        speed_msg, wrench_msg, power_msg, clock_msg = JointState(), WrenchStamped(), BatteryState(), Clock()
        power_msg.voltage, power_msg.present = float(p["test_stand.voltage"]), True
        dt_ns = int(round(p["sample_period"] * 1e9))
        step, wall0, announced, running = 0, time.monotonic(), False, Running(self.context)
        while running.up:
            t_ns = step * dt_ns
            if self.clock_pub is not None:
                stamp(t_ns, clock_msg.clock)
                self.clock_pub.publish(clock_msg)
            for sample in stand.advance(dt_ns / 1e9):
                frame = f"rotor_{sample.rotor}"
                for m in (speed_msg, wrench_msg, power_msg):
                    stamp(t_ns, m.header.stamp)
                    m.header.frame_id = frame
                speed_msg.name, speed_msg.velocity = [frame], [sample.speed]
                wrench_msg.wrench.force.z, wrench_msg.wrench.torque.z = sample.thrust, sample.torque
                power_msg.current = sample.power / power_msg.voltage
                self.speed_pub.publish(speed_msg)
                self.wrench_pub.publish(wrench_msg)
                self.power_pub.publish(power_msg)
            if stand.done and not announced:
                announced = True
                self.get_logger().info("test stand: sweep finished")
            step += 1
            serve_until(executor, wall0 + step * dt_ns / 1e9 / p["real_time_factor"], running)


def main(args=None) -> int:
    return run_node("test_stand", TestStandNode, (__doc__, SCHEMA, TOPICS), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
