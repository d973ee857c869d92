"""The `stack` container: several nodes in one process, each still its own node; a failing one named."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from ros_harness import ROOT, console_scripts, described, graph, params_file, probe, start_simulator

from quad_smc.nodes import container

# A container whose controller raises in its IMU callback once it has flown this many samples armed.
FAILING = """
import sys
from quad_smc.nodes import attitude_controller, container
served = attitude_controller.AttitudeController._on_imu
def failing(self, raw, armed=[0]):
    if self.runtime.mode == "armed":
        armed[0] += 1
        if armed[0] == 1000:
            raise RuntimeError("injected failure in the IMU callback")
    return served(self, raw)
attitude_controller.AttitudeController._on_imu = failing
raise SystemExit(container.main(["stack", *sys.argv[1:]]))
"""


def container_args(tmp: Path, names: list[str], ctl=None, trk=None, sim=None, executor="events") -> list[str]:
    """The container's arguments hosting the described nodes ``names``, each with its own parameters."""
    nodes = [n for n in described(sim=sim, ctl=ctl, trk=trk) if n.name in names]
    from quad_smc.stack.description import container_arguments
    return container_arguments(nodes, [params_file(tmp, n.name, n.params) for n in nodes], executor)


@pytest.mark.unit
@pytest.mark.parametrize("argv, expected", [
    ([], "no node given"),
    (["pilot"], "unknown node 'pilot'"),
    (["player"], "node 'player' is not hosted in a container"),
    (["--executor", "lean", "simulator"], "--executor 'lean': expected one of events, single"),
    (["simulator", "-r", "__ns:=/quad"], "expected --ros-args before its arguments"),
])
def test_bad_arguments_are_refused_before_anything_starts(argv, expected, capsys):
    assert container.main(["stack", *argv]) == 2
    assert expected in capsys.readouterr().err


@pytest.mark.unit
def test_help_shows_the_usage_an_example_and_the_nodes_it_hosts(capsys):
    assert container.main(["stack", "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ros2 run quad_smc stack") and "attitude_controller --ros-args" in out
    assert "nodes: simulator, attitude_controller, position_tracker" in out and "docs/composition.md" in out


@pytest.mark.unit
def test_a_broken_params_file_is_named_with_its_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    seed: [1\n")
    assert container.main(["stack", "simulator", "--ros-args", "--params-file", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:4: malformed YAML" in err and "usage" not in err


@pytest.mark.unit
def test_the_node_names_said_once_are_the_entry_points_the_files_and_the_hosted_nodes():
    """stack/names.py's NODES: the installed ``ros2 run`` entry points (setup.py reads them), one file each under
    quad_smc/nodes/, each hosted by the container or refused with a reason, and all config/stack.yaml starts."""
    import importlib

    from quad_smc.stack import names
    assert console_scripts() == {"quad-smc": "quad_smc.cli:main", names.CONTAINER: "quad_smc.nodes.container:main",
                       **{n: f"quad_smc.nodes.{n}:main" for n in names.NODES}}
    files = {p.stem for p in (ROOT / "quad_smc" / "nodes").glob("*.py")} - {"__init__"}
    assert files == set(names.NODES) | {"container"}
    assert set(names.NODES) == set(names.HOSTED) | set(names.NOT_HOSTED)
    for name, cls in names.HOSTED.items():
        assert hasattr(importlib.import_module(names.node_module(name)), cls)
    started = {n["executable"] for n in yaml.safe_load((ROOT / "config" / "stack.yaml").read_text())["nodes"].values()}
    assert started <= set(names.NODES)


def start_container(g, args: list[str], code: str | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-c", code, *args] if code else [sys.executable, "-m", "quad_smc.nodes.container", *args]
    return g.start("stack", cmd)


@pytest.mark.graph
def test_each_hosted_node_keeps_its_name_namespace_and_parameters_and_sigint_stops_it_cleanly(tmp_path):
    from rcl_interfaces.srv import GetParameters
    with graph(tmp_path) as g:
        args = container_args(g.tmp, ["attitude_controller", "position_tracker"], ctl={"imu_poll": 0.0002},
                              trk={"mission": "waypoints"})
        proc = start_container(g, args)
        with probe(g.domain) as p:
            names = lambda: set(p.node.get_node_names_and_namespaces())     # noqa: E731
            assert p.spin_until(lambda: {("attitude_controller", "/quad"), ("position_tracker", "/quad")} <= names(),
                                30.0), (names(), g.log("stack"))
            ctl = p.call(GetParameters, "/quad/attitude_controller/get_parameters",
                         GetParameters.Request(names=["imu_poll", "controller", "executor"]))
            trk = p.call(GetParameters, "/quad/position_tracker/get_parameters",
                         GetParameters.Request(names=["mission"]))
        assert [v.double_value for v in ctl.values[:1]] == [0.0002]          # its own override
        assert ctl.values[1].string_value == "smc_oc" and ctl.values[2].string_value == "events"
        assert trk.values[0].string_value == "waypoints"
        assert g.stop("stack")["stack"] == 0 and proc.returncode == 0
        log = g.log("stack")
        assert "Traceback" not in log and "on the events executor" in log, log


@pytest.mark.graph
def test_a_bad_parameter_of_one_node_stops_the_container_naming_that_node(tmp_path):
    with graph(tmp_path) as g:
        args = container_args(g.tmp, ["attitude_controller", "position_tracker"], trk={"gravity": -1.0})
        proc = start_container(g, args)
        assert proc.wait(timeout=60) == 2
        log = g.log("stack")
        assert "stack: position_tracker: error:" in log and "gravity" in log, log


@pytest.mark.graph
def test_two_nodes_that_drive_their_own_loop_are_refused(tmp_path):
    with graph(tmp_path) as g:
        stand = g.tmp / "stand.yaml"
        stand.write_text("/**:\n  ros__parameters: {}\n")
        args = container_args(g.tmp, ["simulator"]) + ["--", "test_stand", "--ros-args", "--params-file", str(stand)]
        assert start_container(g, args).wait(timeout=60) == 2
        assert "simulator and test_stand both drive their loop" in g.log("stack"), g.log("stack")


@pytest.mark.flight
def test_a_node_that_raises_stops_the_container_named_and_the_simulators_watchdog_stops_the_motors(tmp_path):
    """The controller and the tracker composed, the simulator in a process of its own (as a driver would be)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool
    seen = {"sim": {}, "motor": []}

    def on_diag(m):
        for s in m.status:
            if s.name.endswith("simulator"):
                seen["sim"] = {v.key: v.value for v in s.values}

    with graph(tmp_path) as g:
        proc = start_container(g, container_args(g.tmp, ["attitude_controller", "position_tracker"],
                                                 trk={"mission": "hover"}), FAILING)
        with probe(g.domain) as p:
            # Subscribed before the flight: the failure comes 2 s of simulated time after arming, a fraction
            # of a second of wall time in lockstep, sooner than a new subscription is matched.
            p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
            p.node.create_subscription(JointState, "/quad/motor_speeds", lambda m: seen["motor"].append(
                max(m.velocity)), QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            p.wait_for_service(SetBool, "/quad/arm")
            # Time starts once this probe's motor-speed subscription is matched too: it must see the spin-up.
            start_simulator(g, {"wait_for_subscribers": ["imu/data", "odom", "motor_speeds"]})
            p.arm("/quad/arm")
            assert p.spin_until(lambda: proc.poll() is not None, 120.0), g.log("stack")
            assert p.spin_until(lambda: int(seen["sim"].get("watchdog_stops", 0)) >= 1, 60.0), g.log("simulator")
            p.spin_until(lambda: False, 1.0)                   # the spin-down's motor speeds
        log = g.log("stack")
    assert proc.returncode == 1
    assert "stack: node /quad/attitude_controller failed: RuntimeError: injected failure" in log, log
    spinning = [i for i, v in enumerate(seen["motor"]) if v > 100.0]            # spinning, then stopped
    assert spinning and spinning[-1] < len(seen["motor"]) - 1 and seen["motor"][-1] < 1.0, seen["motor"][-20:]
