"""docs/interfaces.md's topic table against the publishers the nodes really create, both ways.

Every node executable (setup.py's entry points) is built in this process with its shipped parameter files;
its publishers (rclpy's ``Node.publishers``) give each topic's type and QoS as the code has them: reliability,
durability and depth. Each is a row of the table with that publisher and that QoS, and each row a publisher
names is a topic that node creates.
"""
import importlib
import os
from pathlib import Path

import pytest
import rclpy
from ros_harness import console_scripts, next_domain

pytestmark = pytest.mark.node
ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "config"
AUTOMATIC = {"/parameter_events", "/rosout"}           # rclpy's own, on every node
NOT_BUILT = {"stack": "the container of the others", "player": "publishes a bag's topics, whatever they are"}


def _below(topic: str, namespaces: list[str]) -> str:
    """``topic`` without the first of ``namespaces`` it is below."""
    return next((topic[len(ns):] for ns in namespaces if topic.startswith(ns)), topic)


def executables() -> dict[str, str]:
    """Node executable -> module, from the installed package's console scripts (setup.py's)."""
    return {name: value.split(":")[0] for name, value in console_scripts().items()
            if value.startswith("quad_smc.nodes.")}


def documented() -> dict[str, tuple[str, set[str], str]]:
    """Topic -> (type, publishers, QoS) from the table (topics below the namespace as the table has them)."""
    rows = {}
    for line in (ROOT / "docs" / "interfaces.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`") and "/msg/" in cells[1]:
            rows[cells[0].strip("`")] = (cells[1], {p.strip() for p in cells[2].split(",")}, cells[5])
    return rows


def qos_words(profile) -> str:
    """A QoS profile as the table writes it: 'reliable, transient local, depth 1'."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    words = ["reliable" if profile.reliability == ReliabilityPolicy.RELIABLE else "best effort"]
    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        words.append("transient local")
    return ", ".join(words + [f"depth {profile.depth}"])


@pytest.fixture(scope="module")
def published(tmp_path_factory) -> dict[str, dict[str, tuple[str, str]]]:
    """Node executable -> {topic as the table writes it: (type, QoS words)}, from the nodes themselves (in a
    folder of their own: the recorder opens its bag where it starts)."""
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("nodes"))
    files = ["simulator.yaml", "controllers/large.yaml", "tracker.yaml"]
    # On simulated time, as in a flight: the controller's input_ack exists only then.
    args = ["doc", "--ros-args", "-r", "__ns:=/quad", "-p", "use_sim_time:=true"] + \
        [a for f in files for a in ("--params-file", str(CFG / f))]
    rclpy.init(args=args, domain_id=next_domain())
    out = {}
    try:
        for name, module in executables().items():
            if name in NOT_BUILT:
                continue
            mod = importlib.import_module(module)
            classes = [c for c in vars(mod).values() if isinstance(c, type) and issubclass(c, rclpy.node.Node)
                       and c.__module__ == module]
            assert len(classes) == 1, (name, classes)
            node = classes[0]()
            # The fleet's simulator publishes the simulator's topics below each vehicle's name (its fleet
            # parameter's default: the pair, large and small): the table has them as the simulator's.
            fleet = [f"/{n}/" for n in getattr(getattr(node, "fleet", None), "names", [])]
            try:
                out[name] = {_below(p.topic_name.removeprefix("/quad/"), fleet): (
                    f"{p.msg_type.__module__.split('.')[0]}/msg/{p.msg_type.__name__}", qos_words(p.qos_profile))
                    for p in node.publishers if p.topic_name not in AUTOMATIC}
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown()
        os.chdir(cwd)
    return out


def test_every_node_executable_is_built_or_says_why_not(published):
    assert set(published) | set(NOT_BUILT) == set(executables())
    assert published["simulator"] and published["attitude_controller"] and published["position_tracker"]


def test_every_topic_a_node_publishes_is_documented_with_its_type_and_qos(published):
    doc = documented()
    for node, topics in published.items():
        for topic, (msg_type, qos) in topics.items():
            assert topic in doc, f"{node} publishes {topic}, which docs/interfaces.md does not list"
            doc_type, publishers, doc_qos = doc[topic]
            assert doc_type == msg_type, (topic, doc_type, msg_type)
            assert node in publishers, f"{topic}: published by {node}, the table says {sorted(publishers)}"
            assert doc_qos == qos, f"{topic} from {node}: the table says '{doc_qos}', the code '{qos}'"


def test_every_documented_publisher_publishes_its_topic(published):
    for topic, (_type, publishers, _qos) in documented().items():
        for node in publishers - {"(user)"}:
            assert node in published, f"{topic}: the table names {node}, which is no node executable built here"
            assert topic in published[node], f"{topic}: the table says {node} publishes it; it does not"


def action_fields(path: Path) -> list[list[str]]:
    """The field names (and constants) of an .action file's goal, result and feedback."""
    parts = [[]]
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line == "---":
            parts.append([])
        elif line:
            name = line.split()[1]
            parts[-1].append(name.split("=")[0])
    return parts


def test_every_action_is_documented_with_its_goal_result_and_feedback_fields():
    folder = ROOT / "interfaces" / "quad_smc_interfaces" / "action"
    rows = {}
    for line in (ROOT / "docs" / "interfaces.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`quad_smc_interfaces/action/"):
            rows[cells[0].strip("`").rsplit("/", 1)[1]] = cells[1:]
    actions = sorted(p.stem for p in folder.glob("*.action"))
    assert actions == ["FollowPath", "GoTo", "Land", "Takeoff"] and sorted(rows) == actions
    for action in actions:
        for part, (fields, cell) in zip(("goal", "result", "feedback"), zip(action_fields(folder / f"{action}.action"),
                                                                            rows[action])):
            missing = [f for f in fields if f"`{f}`" not in cell]
            assert not missing, f"{action}'s {part}: docs/interfaces.md does not name {missing}"
