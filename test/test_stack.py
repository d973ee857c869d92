"""The stack described once: `fly`, the launch file and the test harness start the same nodes, the same way."""
import argparse
from pathlib import Path

import launch_stub
import pytest
import yaml

from quad_smc.stack.description import ARGUMENTS, StackArgs, add_arguments, describe, node_commands, parse_overrides

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "flight.launch.py"


def from_ros_args(executable: str, args: list[str]) -> dict:
    """One node's executable, namespace, parameter files and own parameters (its last file) from its ROS args."""
    files = [args[i + 1] for i, word in enumerate(args) if word == "--params-file"]
    return {"executable": executable, "namespace": args[args.index("-r") + 1].split(":=", 1)[1],
            "files": files[:-1], "params": yaml.safe_load(Path(files[-1]).read_text())["/**"]["ros__parameters"],
            "hosted": False}


def hosted(container_args: list[str]) -> tuple[str, dict[str, dict]]:
    """The `stack` container's executor and its nodes, from its arguments."""
    assert container_args[0] == "--executor"
    groups, current = [], []
    for arg in container_args[2:] + ["--"]:
        if arg == "--":
            groups.append(current)
            current = []
        else:
            current.append(arg)
    return container_args[1], {g[0]: {**from_ros_args(g[0], g[1:]), "hosted": True} for g in groups}


def fly_nodes(tmp_path, argv: list[str]) -> dict[str, dict]:
    """What `quad-smc fly ARGV` would start: {node: executable, namespace, parameter files, parameters}, and
    under "stack" the container's executor when the nodes share one process."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(argv)
    args.overrides = parse_overrides(args.param)
    out = {}
    for name, cmd in node_commands(args, tmp_path).items():
        module = cmd[cmd.index("-m") + 1]
        if module == "quad_smc.nodes.container":
            out["stack"], nodes = hosted(cmd[cmd.index("-m") + 2:])
            out.update(nodes)
        else:
            out[name] = from_ros_args(module.rsplit(".", 1)[1], cmd)
    return out


def launch_nodes(**arguments) -> dict[str, dict]:
    out = {}
    for node in launch_stub.nodes(LAUNCH, **arguments):
        if node["executable"] == "stack":
            assert "name" not in node and "namespace" not in node   # they would rename its last node
            out["stack"], nodes = hosted(node["arguments"])
            out.update(nodes)
            continue
        *files, params = node["parameters"]
        out[node["name"]] = {"executable": node["executable"], "namespace": node["namespace"], "files": files,
                             "params": params, "hosted": False}
    return out


@pytest.fixture()
def own_files(tmp_path):
    vehicle = tmp_path / "my_vehicle.yaml"
    vehicle.write_text((ROOT / "config" / "vehicles" / "small.yaml").read_text())
    model = tmp_path / "model.yaml"
    model.write_text("model:\n  k: [1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5]\n  alpha: [1.0e-7, 1.0e-7, 1.0e-7, 1.0e-7]\n")
    return vehicle, model


CASES = {
    "defaults": ([], {}),
    "waypoints, smc, seed": (["--mission", "waypoints", "--controller", "smc", "--seed", "7"],
                             {"mission": "waypoints", "controller": "smc", "seed": 7}),
    "external plant, real time, namespace": (["--plant", "external", "--real-time", "--namespace", "/uav2"],
                                             {"plant": "external", "real_time": "true", "namespace": "/uav2"}),
    "a vehicle given as a path, gains, model and truth files": ("own", "own"),
    "recording": (["--record", "BAG"], {"record": "BAG"}),
    "a process per node": (["--processes", "separate"], {"processes": "separate"}),
    "one process, the single-threaded executor": (["--processes", "one", "--executor", "single"],
                                                  {"processes": "one", "executor": "single"}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fly_and_the_launch_file_start_the_same_nodes_with_the_same_parameters(tmp_path, own_files, case,
                                                                              monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, arguments = CASES[case]
    if argv == "own":
        vehicle, model = own_files
        gains = ROOT / "config" / "controllers" / "large.yaml"
        argv = ["--vehicle", "my_vehicle.yaml", "--gains", str(gains), "--model", "model.yaml",
                "--truth", "model.yaml"]
        arguments = {"vehicle": "my_vehicle.yaml", "gains": str(gains), "model": "model.yaml", "truth": "model.yaml"}
    if "--record" in argv:
        argv[argv.index("BAG")] = arguments["record"] = str(tmp_path / "bag")
    (tmp_path / "fly").mkdir()
    fly, launch = fly_nodes(tmp_path / "fly", argv), launch_nodes(**arguments)
    assert fly == launch
    if case.startswith("a vehicle given as a path"):
        ctl, sim = fly["attitude_controller"]["params"], fly["simulator"]["params"]
        assert ctl["vehicle"] == sim["vehicle"] == str(own_files[0])          # absolute: nodes may run elsewhere
        assert fly["attitude_controller"]["files"] == [str(ROOT / "config" / "controllers" / "large.yaml")]
        assert ctl["model_file"] == sim["truth_file"] == str(own_files[1])
    if case.startswith("external"):
        assert "simulator" not in fly and fly["attitude_controller"]["params"]["use_sim_time"] is False
        assert "stack" not in fly                               # beside a real plant: a process per node
    if case == "defaults":
        assert fly["stack"] == "events" and fly["simulator"]["params"]["executor"] == "events"  # one process
    if case == "a process per node":
        assert "stack" not in fly and set(fly) == {"simulator", "attitude_controller", "position_tracker"}
    if case.startswith("one process"):
        assert fly["stack"] == "single" and fly["attitude_controller"]["params"]["executor"] == "single"
    if case == "recording":
        assert fly["recorder"]["params"]["output"] == str(tmp_path / "bag")
        assert fly["simulator"]["hosted"] and not fly["recorder"]["hosted"]   # an observer: a process of its own


def test_a_vehicle_file_of_its_own_gets_the_default_gains_whatever_its_file_is_called(tmp_path, own_files):
    nodes = {n.name: n for n in describe(StackArgs(vehicle=str(own_files[0])))}
    assert nodes["attitude_controller"].params_files == [ROOT / "config" / "controllers" / "small.yaml"]
    assert list(nodes) == ["simulator", "attitude_controller", "position_tracker"]


def test_every_argument_of_the_stack_is_a_fly_option_and_a_launch_argument():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    options = {a.dest for a in parser._actions}
    assert {name for name, _, _ in ARGUMENTS} <= options
    declared = [a for a in launch_stub.load(LAUNCH).generate_launch_description()
                if type(a).__name__ == "DeclareLaunchArgument"]
    assert [a.args[0] for a in declared] == [name for name, _, _ in ARGUMENTS]


def test_the_harness_starts_the_described_stack():
    import ros_harness
    nodes = {n.name: n for n in ros_harness.described(vehicle="small", trk={"mission": "waypoints"})}
    assert nodes["attitude_controller"].params_files == [ROOT / "config" / "controllers" / "small.yaml"]
    assert nodes["position_tracker"].params["mission"] == "waypoints"
    assert nodes["simulator"].params["wait_for_subscribers"] == ["imu/data", "odom"]


def test_an_executor_or_arrangement_not_offered_is_refused():
    from quad_sim.config import ConfigError
    with pytest.raises(ConfigError, match="executor: expected events or single"):
        StackArgs.from_strings({"executor": "lean"})
    assert describe(StackArgs(processes="separate", executor="single"))[0].params["executor"] == "single"
    with pytest.raises(ConfigError, match="processes: expected auto or one or separate"):
        StackArgs.from_strings({"processes": "two"})


@pytest.mark.unit
def test_the_stack_description_holds_only_what_describe_reads():
    """config/stack.yaml: its nodes, nothing else (a key no code reads would mislead whoever edits it)."""
    from quad_smc.stack.description import stack_file
    assert set(stack_file()) == {"nodes"}


def test_the_stack_arguments_said_once_make_stackargs_and_check_launch_strings():
    from dataclasses import fields

    from quad_smc.stack.description import STACK_ARGUMENTS
    assert [f.name for f in fields(StackArgs)] == [a.name for a in STACK_ARGUMENTS] + ["overrides"]
    assert StackArgs() == StackArgs.from_strings({name: default for name, default, _ in ARGUMENTS})
    assert StackArgs.from_strings({"seed": "7", "real_time": "True", "truth": ""}) == StackArgs(seed=7, real_time=True)
    from quad_sim.config import ConfigError
    for name, bad, expected in (("controller", "lqr", "controller: expected pid or smc or adaptive_smc or smc_oc"),
                                ("seed", "x", "seed: expected an integer"), ("visualize", "yes", "true or false")):
        with pytest.raises(ConfigError, match=expected):
            StackArgs.from_strings({name: bad})
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    parsed = parser.parse_args(["--seed", "3", "--real-time", "--controller", "smc"])
    from quad_smc.stack.description import stack_args
    assert stack_args(argparse.Namespace(**vars(parsed), overrides={})) == \
        StackArgs(seed=3, real_time=True, controller="smc")
