"""The attitude_controller node in this process: what it answers before the graph around it is complete."""
import os

import pytest
import rclpy
from ros_harness import CONFIG, next_domain

from quad_sim.config import ConfigError
from quad_smc.nodes.attitude_controller import AttitudeController

pytestmark = pytest.mark.node


@pytest.fixture
def ros(tmp_path):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=next_domain())
    cwd = os.getcwd()
    os.chdir(tmp_path)
    yield context
    os.chdir(cwd)
    rclpy.try_shutdown(context=context)


def controller(context, *params: str) -> AttitudeController:
    args = ["--ros-args", "-r", "__ns:=/quad", "--params-file", str(CONFIG / "controllers" / "large.yaml")]
    for p in params:
        args += ["-p", p]
    return AttitudeController(context=context, cli_args=args)


def test_under_simulated_time_no_imu_sample_is_answered_until_the_tracker_ends_are_in_the_graph(ros):
    node = controller(ros, "use_sim_time:=true", "wait_for_graph:=[setpoint, mode]")
    try:
        assert node._graph_incomplete() and node._graph_missing == ["setpoint", "mode"]
        # A tracker comes: a setpoint publisher and a mode subscriber.
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String
        peer = rclpy.create_node("tracker_stand_in", namespace="/quad", context=ros)
        peer.create_publisher(PoseStamped, "setpoint", 10)
        peer.create_subscription(String, "mode", lambda m: None, 10)
        try:
            assert not node._graph_incomplete() and node._graph_missing == []
        finally:
            peer.destroy_node()
    finally:
        node.destroy_node()


def test_on_the_wall_clock_the_graph_is_not_waited_for(ros):
    node = controller(ros, "wait_for_graph:=[setpoint, mode]")
    try:
        assert node._graph_missing == []
    finally:
        node.destroy_node()


def test_a_wait_for_graph_entry_that_is_no_topic_of_the_node_is_refused_naming_it(ros):
    with pytest.raises(ConfigError, match="parameter 'wait_for_graph': 'odometry' is no topic this node takes"):
        controller(ros, "use_sim_time:=true", "wait_for_graph:=[odometry]")


def test_the_arm_services_arm_twice_refuse_a_disarm_in_the_air_and_force_it(ros):
    import numpy as np
    from std_srvs.srv import SetBool, Trigger
    node = controller(ros)
    try:
        rt, now = node.runtime, node._now()
        for k in range(400):                               # what the pre-arm checks look at, seen now
            rt.imu(now * 1e-9, now, np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[1e-9 * k, 0.0, 0.0]]),
                   np.array([[0.0, 0.0, 9.81]]))
        rt.sonar(now, now, np.array([-np.inf]))
        rt.setpoint(now * 1e-9, now, 0.0, (1.0, 0.0, 0.0, 0.0))
        first = node._on_arm(SetBool.Request(data=True), SetBool.Response())
        second = node._on_arm(SetBool.Request(data=True), SetBool.Response())
        assert first.success and first.message.startswith("armed after the IMU sample")
        assert second.success and second.message == "already armed" and node._mode_sent == "armed"
        rt.estimator.altitude[:] = 0.8                     # in the air
        refused = node._on_arm(SetBool.Request(data=False), SetBool.Response())
        assert not refused.success and refused.message.startswith("disarm refused: armed in the air at 0.80 m")
        assert rt.mode == "armed" and "force_disarm" in {s.srv_name for s in node.services}
        forced = node._on_force_disarm(Trigger.Request(), Trigger.Response())
        assert forced.success and "(forced)" in forced.message and node._mode_sent == "disarmed"
    finally:
        node.destroy_node()
