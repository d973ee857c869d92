"""Bad input never crashes a node: random and malformed messages, bad files, bad run-time sets."""
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_harness import next_domain, ros_env

pytestmark = pytest.mark.node

import rclpy  # noqa: E402  (conftest stops the run, naming why, when rclpy cannot start a node)
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, math.nan, math.inf, -math.inf]))
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
names = st.lists(st.sampled_from(["rotor_1", "rotor_2", "rotor_3", "rotor_4", "", "rotor_9", "x"]), max_size=6)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain())
    yield ctx
    rclpy.try_shutdown(context=ctx)


def make(context, module, cls, **params):
    import importlib

    from rclpy.parameter import Parameter
    mod = importlib.import_module(f"quad_smc.nodes.{module}")
    rclpy_node = mod.Node.__init__

    def init(self, name, **kw):
        rclpy_node(self, name, context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
                   **kw)
    original = mod.Node.__init__
    mod.Node.__init__ = init
    try:
        node = getattr(mod, cls)()
    finally:
        mod.Node.__init__ = original
    return node


def capture(publisher):
    sent = []
    publisher.publish = sent.append
    return sent


def set_stamp(msg, stamp):
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp


@pytest.fixture(scope="module")
def controller(context):
    node = make(context, "attitude_controller", "AttitudeController")
    node.runtime.arm(node._now())          # armed without the pre-arm checks: every callback's armed path
    yield node
    node.destroy_node()


def check_commands(sent, vmax):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    for raw in sent:                       # the controller publishes its commands as CDR bytes
        v = np.asarray(deserialize_message(raw, JointState).velocity, float)
        assert v.shape == (4,) and np.all(np.isfinite(v)) and np.all(v >= 0) and np.all(v <= vmax)


@SETTINGS
@given(q=st.lists(floats, min_size=4, max_size=4), w=st.lists(floats, min_size=3, max_size=3),
       a=st.lists(floats, min_size=3, max_size=3), stamp=stamps)
def test_controller_imu_callback(controller, q, w, a, stamp):
    from sensor_msgs.msg import Imu
    sent = capture(controller.command_pub)
    msg = Imu()
    set_stamp(msg, stamp)
    msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z = q
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = w
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = a
    controller._on_imu(serialize_message(msg))
    assert len(sent) == 1
    check_commands(sent, controller.vehicle.rotor_speed_max)


@SETTINGS
@given(r=floats, stamp=stamps, q=st.lists(floats, min_size=4, max_size=4), z=floats)
def test_controller_sonar_and_setpoint_callbacks(controller, r, stamp, q, z):
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Imu, Range
    sonar = Range()
    set_stamp(sonar, stamp)
    sonar.range = r
    controller._on_sonar(sonar)
    sp = PoseStamped()
    sp.pose.orientation.w, sp.pose.orientation.x, sp.pose.orientation.y, sp.pose.orientation.z = q
    sp.pose.position.z = z
    controller._on_setpoint(serialize_message(sp))
    assert controller.runtime.reference is None or np.all(np.isfinite(controller.runtime.reference))
    sent = capture(controller.command_pub)
    imu = Imu()
    imu.orientation.w = 1.0
    imu.linear_acceleration.z = 9.81
    imu.angular_velocity.x = float(np.random.default_rng(stamp[1]).normal(0, 0.01))   # not a stuck repeat
    controller._on_imu(serialize_message(imu))
    check_commands(sent, controller.vehicle.rotor_speed_max)
    assert np.all(np.isfinite(controller.runtime.estimator.altitude))


@pytest.fixture(scope="module")
def simulator(context):
    node = make(context, "simulator", "Simulator")
    yield node
    node.destroy_node()


@SETTINGS
@given(vel=st.lists(floats, max_size=6), names=names, stamp=stamps)
def test_simulator_command_callback(simulator, vel, names, stamp):
    from sensor_msgs.msg import JointState
    msg = JointState()
    set_stamp(msg, stamp)
    msg.name, msg.velocity = names, vel
    simulator._on_command(serialize_message(msg))
    c = simulator.sim.command[0]
    assert np.all(np.isfinite(c)) and np.all(c >= 0) and np.all(c <= simulator.vehicle.rotor_speed_max)
    simulator.integrate()
    assert np.all(np.isfinite(simulator.sim.state))


@pytest.fixture(scope="module")
def tracker(context):
    from std_msgs.msg import String
    node = make(context, "position_tracker", "PositionTrackerNode")
    node._on_mode(String(data="armed"))           # the mission runs: every path of the callbacks is taken
    yield node
    node.destroy_node()


@SETTINGS
@given(p=st.lists(floats, min_size=3, max_size=3), q=st.lists(floats, min_size=4, max_size=4),
       v=st.lists(floats, min_size=3, max_size=3), stamp=stamps, goal=st.lists(floats, min_size=3, max_size=3))
def test_tracker_odom_and_goal_callbacks(tracker, p, q, v, stamp, goal):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    sent = capture(tracker.pub)
    m = Odometry()
    set_stamp(m, stamp)
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = p
    o = m.pose.pose.orientation
    o.w, o.x, o.y, o.z = q
    m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = v
    tracker._on_odom(serialize_message(m))
    g = PoseStamped()
    g.pose.position.x, g.pose.position.y, g.pose.position.z = goal
    g.pose.orientation.w = 1.0
    tracker._on_goal(g)
    for raw in sent:
        s = deserialize_message(raw, PoseStamped)
        vals = [s.pose.position.x, s.pose.position.y, s.pose.position.z, s.pose.orientation.w,
                s.pose.orientation.x, s.pose.orientation.y, s.pose.orientation.z]
        assert all(math.isfinite(x) for x in vals)


@pytest.fixture(scope="module")
def identifier(context, tmp_path_factory):
    node = make(context, "param_identifier", "ParamIdentifier")
    yield node
    node.destroy_node()


@SETTINGS
@given(frame=st.sampled_from(["rotor_1", "rotor_4", "rotor_0", "rotor_x", "", "rotor_5"]), value=floats,
       stamp=stamps, names=names, vel=st.lists(floats, max_size=3))
def test_identifier_callbacks(identifier, frame, value, stamp, names, vel):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import BatteryState, JointState
    js = JointState(name=names, velocity=vel)
    set_stamp(js, stamp)
    identifier._on_speed(js)
    w = WrenchStamped()
    set_stamp(w, stamp)
    w.header.frame_id, w.wrench.force.z = frame, value
    identifier._on_wrench(w)
    b = BatteryState(voltage=12.0, current=value)
    set_stamp(b, stamp)
    b.header.frame_id = frame
    identifier._on_power(b)
    for samples in identifier.samples.values():
        assert all(all(math.isfinite(x) for x in s) and s[0] > 0 for s in samples)


def test_invalid_run_time_set_is_refused_with_the_reason_and_the_old_value_stays(controller):
    from rclpy.parameter import Parameter
    before = controller.params["gains.smc.M"]
    result = controller.set_parameters([Parameter("gains.smc.M", Parameter.Type.DOUBLE_ARRAY, [1.0, -2.0, 3.0, 4.0])])
    assert not result[0].successful and "gains.smc.M" in result[0].reason and "> 0" in result[0].reason
    assert controller.params["gains.smc.M"] == before
    assert list(controller.get_parameter("gains.smc.M").value) == before
    ok = controller.set_parameters([Parameter("gains.smc.M", Parameter.Type.DOUBLE_ARRAY, [12.0, 12.0, 2.0, 4.0])])
    assert ok[0].successful and controller.params["gains.smc.M"] == [12.0, 12.0, 2.0, 4.0]
    assert np.allclose(controller.runtime.ctrl.law.M[0], [12.0, 12.0, 2.0, 4.0])   # and the law flies with it


@pytest.mark.parametrize("node", ["simulator", "attitude_controller", "position_tracker", "param_identifier"])
def test_malformed_params_file_names_path_and_line(tmp_path, node):
    path = tmp_path / "bad.yaml"
    path.write_text("/**:\n  ros__parameters:\n    seed: [1, 2\n")
    out = subprocess.run([sys.executable, "-m", f"quad_smc.nodes.{node}", "--ros-args", "--params-file", str(path)],
                         env=ros_env(next_domain()), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and f"{path}:" in out.stderr and "malformed YAML" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr


def test_faults_can_be_injected_at_run_time_and_bad_lines_are_refused(simulator):
    from std_msgs.msg import String
    sim = simulator.sim
    before, k = len(sim.faults.faults), sim.plant.k[0, 1]
    simulator._on_fault(String(data="rotor_loss start=0 rotor=2 effectiveness=0.5"))
    assert len(sim.faults.faults) == before + 1
    sim.samples()
    assert sim.plant.k[0, 1] == pytest.approx(0.5 * k)
    simulator._on_fault(String(data="rotor_loss start=0 rotor=9"))        # refused, logged
    assert len(sim.faults.faults) == before + 1
    simulator._on_fault(String(data="clear"))
    assert not sim.faults.faults and sim.plant.k[0, 1] == k


def test_ctrl_c_landing_in_a_finalizer_is_not_reported_other_errors_are():
    """A SIGINT that arrives while numba's type cache runs a weakref callback is unraisable there; the node
    stops anyway, so it is not printed as an ignored exception (seen on Python 3.13); anything else is."""
    import types

    from quad_smc.ros.node import stopping_is_not_an_error
    reported = []
    for exc in (KeyboardInterrupt(), ValueError("a real one")):
        stopping_is_not_an_error(types.SimpleNamespace(exc_value=exc), _default=reported.append)
    assert [type(u.exc_value) for u in reported] == [ValueError]


def test_the_arm_service_refuses_with_the_failing_pre_arm_check_and_land_answers(context):
    from std_srvs.srv import SetBool, Trigger
    node = make(context, "attitude_controller", "AttitudeController")
    try:
        answer = node._on_arm(SetBool.Request(data=True), SetBool.Response())
        assert not answer.success and answer.message.startswith("arming refused: no IMU sample yet"), answer
        assert node.runtime.mode == "disarmed"
        assert node._on_arm(SetBool.Request(data=False), SetBool.Response()).success     # disarming: always
        landing = node._on_land(Trigger.Request(), Trigger.Response())
        assert landing.success and landing.message == "disarmed: motors off"
    finally:
        node.destroy_node()


def test_a_parameter_without_default_takes_the_params_file_value_and_else_names_itself(context):
    import rclpy
    from rclpy.parameter import Parameter

    from quad_sim.config import ConfigError, Param
    from quad_smc.ros.node import SchemaParameters
    schema = (Param("gains.k", "float[]", None, "a gain without default", low=0.0, high=10.0),
              Param("name", "str", "x", "one with a default"))
    given = rclpy.create_node("given", context=context,
                              parameter_overrides=[Parameter("gains.k", value=[1.0, 2.0])])
    missing = rclpy.create_node("missing", context=context)
    try:
        assert SchemaParameters(given, schema).values == {"gains.k": [1.0, 2.0], "name": "x"}
        with pytest.raises(ConfigError, match=r"parameter 'gains.k' has no default and was not given \(a params "
                                              r"file or -p gains.k:=VALUE\): expected"):
            SchemaParameters(missing, schema)
    finally:
        given.destroy_node()
        missing.destroy_node()


def test_with_odometry_as_the_altitudes_source_the_controller_takes_odom(context):
    from nav_msgs.msg import Odometry
    plain = make(context, "attitude_controller", "AttitudeController")
    node = make(context, "attitude_controller", "AttitudeController", altitude_source="odometry")
    try:
        assert "odom" not in {s.topic_name.rsplit("/", 1)[-1] for s in plain.subscriptions}
        assert "odom" in {s.topic_name.rsplit("/", 1)[-1] for s in node.subscriptions}
        msg = Odometry()
        msg.header.stamp.sec, msg.pose.pose.position.z = 3, 0.7
        for _ in range(200):
            node._on_odom(msg)
            msg.header.stamp.nanosec += 10_000_000
        assert node.runtime.estimator.altitude[0] == pytest.approx(0.7, abs=0.05)
    finally:
        plain.destroy_node()
        node.destroy_node()


def test_the_arm_service_refuses_an_imu_whose_stamps_say_another_rate_than_imu_rate(context):
    """The runtime's IMU-rate check, as the node answers it: samples stamped 4 ms apart (250 Hz) against
    imu_rate 500 Hz; every other pre-arm check passes."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, Range
    from std_srvs.srv import SetBool
    node = make(context, "attitude_controller", "AttitudeController")
    try:
        now = node.get_clock().now().nanoseconds
        noise = np.random.default_rng(0).normal(0.0, 1e-3, 60)
        for n in range(60):
            t = now - (59 - n) * 4_000_000
            m = Imu()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 1_000_000_000)
            m.orientation.w = 1.0
            m.angular_velocity.x = float(noise[n])
            m.linear_acceleration.z = 9.81
            node._on_imu(serialize_message(m))
        r = Range()
        r.header.stamp.sec, r.header.stamp.nanosec = divmod(now, 1_000_000_000)
        r.range = -math.inf
        node._on_sonar(r)
        sp = PoseStamped()
        sp.header.stamp = r.header.stamp
        sp.pose.orientation.w = 1.0
        node._on_setpoint(serialize_message(sp))
        answer = node._on_arm(SetBool.Request(data=True), SetBool.Response())
        assert not answer.success and "the IMU samples arrive at 250 Hz (by their stamps) but imu_rate is 500 Hz" \
            in answer.message, answer
        assert node.runtime.mode == "disarmed"
    finally:
        node.destroy_node()
