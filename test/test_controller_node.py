"""The attitude_controller node in this process: what it answers before the graph around it is complete."""
import os

import pytest
import rclpy
from ros_harness import CONFIG, KERNELS, next_domain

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


def test_a_steady_sample_flown_from_its_bytes_answers_what_the_stages_answer(ros):
    """Two controllers take the same IMU bytes, ranges and setpoints: one flies steady samples from the bytes
    in one compiled call (ros/fused_wire.py), the other decodes, runs the runtime and packs stage by stage.
    Their commands are the same, stamp and speeds, sample by sample: through arming, invalid and stuck samples (the
    gate's rejection inside the compiled call), big-endian bytes and a message object, and a tilt stop."""
    import numpy as np
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, Range
    from std_srvs.srv import SetBool
    compiled, staged = (controller(ros, "use_sim_time:=true", "imu_stuck_samples:=3") for _ in range(2))
    staged._fused_wire = None
    sent = {id(compiled): [], id(staged): []}
    for node in (compiled, staged):
        node.command_pub.publish = sent[id(node)].append
    done, fused_done = [], compiled.runtime.fused_done             # called after each compiled call
    compiled.runtime.fused_done = lambda *a: done.append(a[2:4]) or fused_done(*a)
    rng = np.random.default_rng(5)
    try:
        for i in range(1, 700):
            t = divmod(i * 2_000_000, 1_000_000_000)
            if i % 10 == 0:
                sonar = Range(range=1.0)
                sonar.header.stamp.sec, sonar.header.stamp.nanosec = t
                raws = [serialize_message(sonar)]
            else:
                raws = []
            setpoint = PoseStamped()
            setpoint.header.stamp.sec, setpoint.header.stamp.nanosec = t
            setpoint.pose.position.z, setpoint.pose.orientation.w = 1.0, 1.0
            imu = Imu()
            imu.header.stamp.sec, imu.header.stamp.nanosec = t
            q = np.array([1.0, 0.0, 0.0, 0.0]) + rng.normal(0, 0.01 if i < 600 else 0.6, 4)
            (imu.orientation.w, imu.orientation.x, imu.orientation.y, imu.orientation.z) = q / np.linalg.norm(q)
            w = rng.normal(0, 0.2, 3)
            if i % 97 == 0:
                w[1] = np.nan                             # invalid
            if 300 <= i < 306:
                w[:] = 0.0                                # the same sample again: stuck after three
                imu.orientation.w, imu.orientation.x, imu.orientation.y, imu.orientation.z = 1.0, 0.0, 0.0, 0.0
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = w
            imu.linear_acceleration.z = 9.81 + (rng.normal(0, 0.3) if not 300 <= i < 306 else 0.0)
            raw = serialize_message(imu)
            for node in (compiled, staged):
                for r in raws:
                    node._on_sonar(r)
                if i % 5 == 0:
                    node._on_setpoint(serialize_message(setpoint))
                node._on_imu(imu if i % 50 == 7 else raw)   # now and then a message, not bytes
                if i == 30:
                    assert node._on_arm(SetBool.Request(data=True), SetBool.Response()).success
        assert compiled.runtime.mode == staged.runtime.mode == "emergency_stop"     # the tilt: same sample
        assert len(sent[id(compiled)]) == len(sent[id(staged)]) == 699
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        read = [[(m.header.stamp.sec, m.header.stamp.nanosec, list(m.velocity))
                 for m in (deserialize_message(b, JointState) for b in sent[id(node)])] for node in (compiled, staged)]
        assert read[0] == read[1]                         # (their padding bytes differ: each template's own)
        assert len({tuple(v) for _, _, v in read[0]}) > 500
        assert len(done) > 500 and {(1, 0), (0, 1)} <= set(done)      # the gate's rejections among them
        assert compiled.runtime.rejected == staged.runtime.rejected and compiled.runtime.rejected["imu_stuck"]
    finally:
        for node in (compiled, staged):
            node.destroy_node()


_NO_COMPILING_ONCE_UP = """
import sys
import numpy as np, rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, Range
from std_srvs.srv import SetBool
from quad_smc.nodes.attitude_controller import AttitudeController
from nav_msgs.msg import Odometry
from quad_smc.ros.cdr_codecs import CommandReader, decode_odometry_into, warm_up
from quad_smc.ros.messages import ROTOR_NAMES

rclpy.init(domain_id=%d)
node = AttitudeController(cli_args=["--ros-args", "--params-file", "%s", "-p", "use_sim_time:=true"])
warm_up()                                       # what the simulator and the tracker call first
ready, reader, row, commands = kernels(), CommandReader(2000.0), np.zeros(4), []
node.command_pub.publish = commands.append
for i in range(1, 300):
    t = divmod(i * 2_000_000, 1_000_000_000)
    sonar, setpoint, imu = (Range(range=1.0), PoseStamped(), Imu())
    for msg in (sonar, setpoint, imu):
        msg.header.stamp.sec, msg.header.stamp.nanosec = t
    setpoint.pose.position.z = setpoint.pose.orientation.w = imu.orientation.w = 1.0
    imu.linear_acceleration.z, imu.angular_velocity.x = 9.81, 1e-6 * i
    if i %% 10 == 0:
        node._on_sonar(serialize_message(sonar))
    if i %% 5 == 0:
        node._on_setpoint(serialize_message(setpoint))
    node._on_imu(serialize_message(imu))
    reader(commands[-1], row)
    odometry = Odometry(child_frame_id="base_link")
    odometry.header.frame_id = "odom"
    decode_odometry_into(serialize_message(odometry), np.zeros(14))
    if i == 30:
        assert node._on_arm(SetBool.Request(data=True), SetBool.Response()).success
late = {k: n - ready.get(k, 0) for k, n in kernels().items() if n > ready.get(k, 0)}
print(node.runtime.mode, late)
node.destroy_node()
rclpy.shutdown()
"""


def test_the_controller_node_and_the_decoders_compile_nothing_once_they_are_up():
    """In a fresh interpreter: once the controller node is up (and the codecs warmed, as the simulator and the
    tracker warm them), its samples from the bytes, the fused ones in the compiled call, the simulator's
    reading of its commands and the tracker's of odometry compile nothing and load nothing from numba's
    cache (a load in flight stalls the stack)."""
    import subprocess
    import sys
    script = KERNELS + _NO_COMPILING_ONCE_UP % (next_domain(), CONFIG / "controllers" / "large.yaml")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "armed {}", out.stdout
