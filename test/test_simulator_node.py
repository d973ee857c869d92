"""The simulator node's loop pieces, in-process: samples prepared ahead are the samples sent at once."""
from pathlib import Path

import pytest
from ros_harness import next_domain

pytestmark = pytest.mark.node

import rclpy  # noqa: E402  (conftest stops the run, naming why, when rclpy cannot start a node)

CONFIG = Path(__file__).resolve().parents[1] / "config" / "simulator.yaml"


@pytest.fixture()
def make_sim():
    """Simulator nodes (real-time pacing) whose publishers record instead of sending."""
    from rclpy.serialization import deserialize_message

    from quad_smc.nodes.simulator import Simulator
    rclpy.init(args=["sim", "--ros-args", "--params-file", str(CONFIG), "-p", "lockstep:=false",
                     "-p", "cpu_wake_latency_us:=-1"], domain_id=next_domain())
    nodes = []

    def make():
        node = Simulator()
        node.sent = []
        for name in ("imu_pub", "sonar_pub", "odom_pub", "motor_pub", "clock_pub", "diag_pub"):
            pub = getattr(node, name)
            # CDR bytes decoded (their alignment padding is whatever the template's buffer held)
            pub.publish = lambda msg, name=name, t=pub.msg_type: node.sent.append(
                (name, repr(deserialize_message(msg, t) if isinstance(msg, bytes) else msg)))
        nodes.append(node)
        return node
    try:
        yield make
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def step(sim):
    """One period as the real-time loop runs it: the sample out, then what waits for the answer, then the plant."""
    sent = sim.send_prepared() if sim._outbox is not None else sim.publish_due()
    sim.publish_after()
    sim.integrate()
    return sent


def test_a_sample_prepared_ahead_is_the_sample_sent_at_once(make_sim):
    at_once, ahead = make_sim(), make_sim()
    for _ in range(30):                        # 60 ms: sonar (50 Hz) and odometry (100 Hz) samples among them
        assert step(at_once)
        assert step(ahead)
        before = len(ahead.sent)
        assert ahead.publish_due(ahead=True)   # the next one, ready before its time ...
        assert len(ahead.sent) == before       # ... and held until sent
    assert sum(name == "imu_pub" for name, _ in at_once.sent) == 30
    assert ahead.sent == at_once.sent          # the same samples, in the same order


def test_a_prepared_sample_is_sent_once(make_sim):
    sim = make_sim()
    assert sim.publish_due(ahead=True) and sim.sent == []
    assert sim.send_prepared()
    assert sim.sent[-1][0] == "imu_pub" and sim._awaiting == 0
    count = len(sim.sent)
    assert not sim.send_prepared() and len(sim.sent) == count


def test_the_first_answer_counts_from_its_sample_and_an_unanswered_one_is_a_miss(make_sim):
    from quad_smc.ros.cdr_codecs import JointStateWire
    sim = make_sim()
    wire = JointStateWire(("rotor_1", "rotor_2", "rotor_3", "rotor_4"))
    for _ in range(5):                          # five samples; the controller's first answer is to the last
        step(sim)
    sim._on_command(wire.pack(*divmod(sim._awaiting, 1_000_000_000), (500.0,) * 4))
    assert sim.stats["answered"] == 1 and sim.latency.from_due.n == 1
    assert list(sim.sim.command[0]) == [500.0] * 4
