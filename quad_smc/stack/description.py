"""The flight stack described once: which nodes, with which parameter files and parameters.

``config/stack.yaml`` lists the nodes; :func:`describe` adds what the
arguments say (vehicle, rotors or truth file, controller, gains, model,
mission, seed, plant, namespace, recording, per-node overrides) and returns
one :class:`NodeLaunch` per node to start. ``quad-smc fly`` turns them into
processes, ``launch/flight.launch.py`` into launch_ros ``Node`` actions, the
tests into processes of their own: the same nodes with the same parameters
for the same arguments. No ROS in here.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from quad_sim.config import ConfigError, config_path, package_share
from quad_sim.vehicle import load_vehicle

from . import options
from ..control.gains import gains_file, load_gains

DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")   # ROS_AUTOMATIC_DISCOVERY_RANGE

# The arguments of the stack: `fly` options and launch arguments alike (name, default, help).
ARGUMENTS = (
    ("vehicle", "large", "vehicle file: large, small, micro, heavy or a path"),
    ("rotors", "nonidentical", "the simulator's rotor set (of the vehicle file)"),
    ("truth", "", "identified-coefficients YAML as the simulator's rotor truth (instead of rotors)"),
    ("controller", "smc_oc", "pid, smc, adaptive_smc or smc_oc"),
    ("gains", "", "controller parameter file (default: config/controllers/<vehicle name>.yaml, else "
                  "config/controllers/default.yaml)"),
    ("model", "", "identified rotor coefficients for the controller's mixer"),
    ("mission", "hover", "hover or waypoints"),
    ("seed", "0", "the simulator's seed (same seed, same flight)"),
    ("plant", "sim", "sim: start the simulator; external: a driver started on its own (docs/hardware.md), "
                     "use_sim_time off"),
    ("real_time", "false", "the simulator steps on the wall clock instead of in lockstep"),
    ("namespace", "/quad", "namespace of the vehicle's nodes"),
    ("record", "", "record the flight into this rosbag2 folder (MCAP)"),
    ("visualize", "false", "also start the visualizer: markers for RViz and Foxglove on `visualization`"),
    ("processes", "auto", "one: every node in one process (the `stack` container); separate: a process per "
                          "node; auto: one with the simulator, separate with plant external (docs/composition.md)"),
    ("executor", "events", "every node's executor: events or single (rclpy's), or lean (private rclpy API; "
                           "not with processes one)"),
)
PROCESSES = ("auto", "one", "separate")
EXECUTORS = ("events", "single", "lean")
CONTAINER = "stack"          # the container's executable (quad_smc/nodes/container.py)


@dataclass
class StackArgs:
    vehicle: str = "large"
    rotors: str = "nonidentical"
    truth: str | None = None
    controller: str = "smc_oc"
    gains: str | None = None
    model: str | None = None
    mission: str = "hover"
    seed: int = 0
    plant: str = "sim"
    real_time: bool = False
    namespace: str = "/quad"
    record: str | None = None
    visualize: bool = False
    processes: str = "auto"
    executor: str = "events"
    overrides: dict = field(default_factory=dict)     # {node: {parameter: value}}, applied last

    @property
    def one_process(self) -> bool:
        """Whether the nodes share one process. auto: with the simulator, for speed; beside a real plant each
        node keeps its own, so that one failing leaves the controller's failsafes to land (composition.md)."""
        return self.processes == "one" or (self.processes == "auto" and self.plant == "sim")

    @classmethod
    def from_strings(cls, values: dict[str, str]) -> "StackArgs":
        """From launch arguments (strings; "" for none)."""
        v = {k: (x if x != "" else None) for k, x in values.items()}
        try:
            seed = int(v.get("seed") or 0)
        except ValueError:
            raise ConfigError(f"seed: expected an integer, got {v['seed']!r}") from None
        flags = {}
        for name in ("real_time", "visualize"):
            flags[name] = str(v.get(name) or "false").lower()
            if flags[name] not in ("true", "false"):
                raise ConfigError(f"{name}: expected true or false, got {v[name]!r}")
        for name, choices in (("processes", PROCESSES), ("executor", EXECUTORS)):
            if v.get(name) is not None and v[name] not in choices:
                raise ConfigError(f"{name}: expected {' or '.join(choices)}, got {v[name]!r}")
        return cls(**{**{k: x for k, x in v.items() if k in cls.__dataclass_fields__ and x is not None},
                      "seed": seed, **{k: f == "true" for k, f in flags.items()}})


@dataclass
class NodeLaunch:
    """One node to start: ``python -m module`` or ``ros2 run quad_smc executable``, in ``namespace``,
    with ``params_files`` in order and then ``params``."""

    name: str
    executable: str
    namespace: str
    params_files: list[Path]
    params: dict
    observer: bool = False      # a process of its own, also when the others share one

    @property
    def module(self) -> str:
        return f"quad_smc.nodes.{self.executable}"


def stack_file() -> dict:
    path = package_share() / "config" / "stack.yaml"
    with open(path) as f:
        return yaml.safe_load(f)


def _path(value: str | None) -> str | None:
    """A file argument as an absolute path (the nodes may run elsewhere)."""
    return str(Path(value).resolve()) if value else None


def _vehicle(value: str) -> str:
    """A vehicle given as a path, made absolute; a shipped name as it is."""
    path = Path(value)
    return str(path.resolve()) if path.suffix in (".yaml", ".yml") or path.exists() else value


def describe(args: StackArgs) -> list[NodeLaunch]:
    """The nodes the arguments ask for, in start order."""
    stack, cfg = stack_file(), package_share() / "config"
    if args.one_process and args.executor == "lean":
        raise ConfigError("executor 'lean' runs one node alone: with processes one, use events or single")
    vehicle = _vehicle(args.vehicle)
    gains = _path(args.gains) or str(gains_file(load_vehicle(vehicle).name))
    sim_time = args.plant == "sim"
    own = {
        "simulator": {"vehicle": vehicle, "rotor_set": args.rotors, "seed": args.seed,
                      "lockstep": not args.real_time, **({"truth_file": _path(args.truth)} if args.truth else {})},
        "attitude_controller": {"vehicle": vehicle, "controller": args.controller,
                                **({"model_file": _path(args.model)} if args.model else {})},
        "position_tracker": {"mission": args.mission},
        "recorder": {"output": _path(args.record)} if args.record else {},
        "visualizer": _visualizer(stack, cfg, vehicle, args) if args.visualize else {},
    }
    out = []
    for name, node in stack["nodes"].items():
        if node.get("plant", args.plant) != args.plant or (node.get("optional") and not own.get(name)):
            continue
        params = {**node.get("params", {}), **own.get(name, {}), "executor": args.executor}
        if node.get("sim_time"):
            params["use_sim_time"] = sim_time
        params.update(args.overrides.get(name, {}))
        files = [Path(gains) if f == "{gains}" else cfg / f for f in node.get("params_files", [])]
        out.append(NodeLaunch(name, node["executable"], args.namespace, files, params, node.get("observer", False)))
    _await_odometry(out, gains, args.overrides)
    return out


def _await_odometry(nodes: list[NodeLaunch], gains: str, overrides: dict) -> None:
    """A controller that corrects its altitude with odometry takes it as an input: a lockstep step waits for it
    too (the simulator's lockstep_inputs), unless the arguments set those."""
    sim = next((n for n in nodes if n.name == "simulator"), None)
    if (sim is None or "lockstep_inputs" in overrides.get("simulator", {})
            or "odom" in sim.params.get("lockstep_inputs", ())):
        return
    source = (overrides.get("attitude_controller", {}).get("altitude_source")
              or load_gains(gains).get("altitude_source", "sonar"))
    if source != "sonar" and sim.params.get("lockstep_inputs"):
        sim.params["lockstep_inputs"] = [*sim.params["lockstep_inputs"], "odom"]


def config_files(args: StackArgs) -> list[Path]:
    """The config files the nodes are given: the stack description, each node's parameter files, the vehicle
    file, a truth or model file (what `fly`'s summary names)."""
    files = [package_share() / "config" / "stack.yaml"]
    for node in describe(args):
        files += node.params_files
    files.append(config_path("vehicles", _vehicle(args.vehicle)))
    files += [Path(f) for f in (args.truth, args.model) if f]
    return list(dict.fromkeys(f.resolve() for f in files))



def name_config(files, summary: dict) -> None:
    """Name the config files read in ``summary``; say on stderr when the checkout holds another version."""
    import sys

    from quad_sim.config import stale_in_checkout
    summary["config_files"] = [str(f) for f in files]
    for line in stale_in_checkout(files):
        print(f"quad-smc: note: {line}", file=sys.stderr)


def config_line(files) -> str:
    """The config files read, as the one line the summaries print."""
    return "config: " + ", ".join(str(f) for f in files)


def _visualizer(stack: dict, cfg: Path, vehicle: str, args: StackArgs) -> dict:
    """The visualizer's parameters: the vehicle, and the mission's targets as the tracker will have them
    (its parameter files, then its overrides), so the targets are described once."""
    from quad_sim.config import read_param_file
    tracker = stack["nodes"]["position_tracker"]
    values: dict = {}
    for f in tracker.get("params_files", []):
        values.update(read_param_file(cfg / f, ["position_tracker"]).values)
    values.update({"mission": args.mission, **args.overrides.get("position_tracker", {})})
    keys = ("mission", "hover_position", "waypoints.names", "waypoints.x", "waypoints.y", "waypoints.z")
    return {"vehicle": vehicle, **{k: values[k] for k in keys if k in values}}


def write_params(folder: Path, name: str, values: dict) -> Path:
    """``values`` as the parameter file ``folder/<name>.yaml`` (for every node: ``/**``)."""
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))   # one file per node
    return path


def ros_arguments(node: NodeLaunch, params_file: Path) -> list[str]:
    """The node's ``--ros-args``: its namespace, its parameter files, then ``params_file`` (its own values)."""
    out = ["--ros-args", "-r", f"__ns:={node.namespace}"]
    for path in node.params_files + [params_file]:
        out += ["--params-file", str(path)]
    return out


def container_arguments(nodes: list[NodeLaunch], files: list[Path], executor: str) -> list[str]:
    """The `stack` container's arguments hosting ``nodes`` (``files``: each one's own parameter file)."""
    out = ["--executor", executor]
    for i, (node, path) in enumerate(zip(nodes, files)):
        out += (["--"] if i else []) + [node.executable] + ros_arguments(node, path)
    return out


def node_commands(args, folder: Path) -> dict[str, list[str]]:
    """`fly`'s arguments as the stack description's nodes, as commands (``python -m``), each node's own
    parameters in a file of ``folder``: one per node, or one container (``stack``) with processes one."""
    described = stack_args(args)
    nodes = describe(described)
    files = [write_params(folder, node.name, node.params) for node in nodes]
    cmds = {}
    if described.one_process:
        hosted = [(n, f) for n, f in zip(nodes, files) if not n.observer]
        cmds[CONTAINER] = [sys.executable, "-m", "quad_smc.nodes.container",
                           *container_arguments(*map(list, zip(*hosted)), described.executor)]
    for node, path in zip(nodes, files):
        if node.observer or not described.one_process:
            cmds[node.name] = [sys.executable, "-m", node.module, *ros_arguments(node, path)]
    return cmds


def stack_args(args) -> StackArgs:
    return StackArgs(vehicle=args.vehicle, rotors=args.rotors, truth=args.truth, controller=args.controller,
                     gains=args.gains, model=args.model, mission=args.mission, seed=args.seed, plant=args.plant,
                     real_time=args.real_time, namespace=args.namespace, record=args.record,
                     visualize=getattr(args, "visualize", False), processes=getattr(args, "processes", "auto"),
                     executor=getattr(args, "executor", "events"), overrides=args.overrides)


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``NODE:NAME=VALUE`` items (VALUE read as YAML) as {node: {name: value}}; the node validates the value."""
    out: dict[str, dict] = {}
    if not items:
        return out
    from .parameters import CONTROLLER_SCHEMA, SIMULATOR_SCHEMA, TRACKER_NODE_SCHEMA, VISUALIZER_SCHEMA
    schemas = {"simulator": SIMULATOR_SCHEMA, "attitude_controller": CONTROLLER_SCHEMA,
               "position_tracker": TRACKER_NODE_SCHEMA, "visualizer": VISUALIZER_SCHEMA}
    floats = {node: {p.name for p in schema if p.kind == "float"} for node, schema in schemas.items()}
    for item in items:
        node, sep, rest = item.partition(":")
        name, eq, value = rest.partition("=")
        if not (sep and eq and name) or node not in schemas:
            raise ConfigError(f"--param '{item}': expected NODE:NAME=VALUE with NODE one of {', '.join(schemas)}")
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--param '{item}': the value is not YAML ({exc.problem})") from None
        if name in floats[node] and type(value) is int:
            value = float(value)             # YAML reads 0 as an integer; the parameter is a double
        declared = next((p for p in schemas[node] if p.name == name), None)
        if declared is not None:             # checked now, as the node would at start, before anything starts
            try:
                declared.check(value)
            except ConfigError as exc:
                raise ConfigError(f"--param '{item}': {exc}") from None
        out.setdefault(node, {})[name] = value
    return out


ARM_AT_S = 0.5       # `fly` arms at this simulated time by default: after the first sonar and setpoint samples


def add_arguments(p) -> None:
    """`quad-smc fly`'s options: the stack's arguments (ARGUMENTS) and how the flight is watched."""
    p.add_argument("--vehicle", default="large", metavar="NAME|PATH",
                   help="vehicle file: large, small, micro, heavy or a path (default: large)")
    p.add_argument("--rotors", default="nonidentical", help="the simulator's rotor set (default: nonidentical)")
    p.add_argument("--truth", metavar="PATH", help="identified-coefficients YAML as the simulator's rotor truth")
    p.add_argument("--controller", default="smc_oc", choices=("pid", "smc", "adaptive_smc", "smc_oc"))
    p.add_argument("--gains", metavar="PATH",
                   help="controller parameter file (default: config/controllers/<vehicle name>.yaml, "
                        "else config/controllers/default.yaml)")
    p.add_argument("--model", metavar="PATH", help="identified rotor coefficients for the controller's mixer")
    p.add_argument("--mission", default="hover", choices=("hover", "waypoints"))
    p.add_argument("--duration", type=options.number(8.0, 3600.0, unit="s"), default=None,
                   help="simulated flight time after arming, at least 8 s: a hover's take-off and hold "
                        "(default: 30 hover, 40 waypoints)")
    p.add_argument("--arm-at", type=options.number(0.0, 3600.0, unit="s"), default=None, metavar="S",
                   help=f"arm after the IMU sample at S s of simulated time, through the pre-arm checks (the "
                        f"controller's arm_at), and land at S + --duration (land_at): the same flight on any "
                        f"host (default {ARM_AT_S:g}; not with --plant external, which arms on the service "
                        f"once the checks pass)")
    p.add_argument("--fault", action="append", default=[], metavar="LINE",
                   help="a fault for the simulator, as `quad-smc simulate --fault` takes it, e.g. 'dropout "
                        "start=8 duration=0.2 sensor=imu' (times in simulated s from the start: with --arm-at "
                        "they fall at the same place of every flight; docs/safety.md); repeatable")
    p.add_argument("--steady-from", type=options.number(0.0, unit="s"), default=5.0,
                   help="steady window starts this long after arming [s]")
    p.add_argument("--steady-until", type=options.number(0.0, low_open=True, unit="s"), default=None, metavar="S",
                   help="steady window ends this long after arming [s] (default: --duration; "
                        "`quad-smc analyze --until` takes the same window from a bag)")
    p.add_argument("--seed", type=options.seed, default=0,
                   help=f"the simulator's seed, 0 to {options.SEED_MAX}; same seed, same flight (default 0)")
    p.add_argument("--real-time", action="store_true", help="step on the wall clock instead of lockstep")
    p.add_argument("--namespace", type=options.namespace, default="/quad",
                   help="namespace of the vehicle's nodes (default: /quad)")
    p.add_argument("--domain", type=options.domain, default=None,
                   help="ROS domain id (default: a random one; with --plant external, your driver's)")
    p.add_argument("--discovery-range", choices=DISCOVERY_RANGES,
                   default="LOCALHOST", help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes and the monitor "
                                             "(default: LOCALHOST; SUBNET for a driver on another computer)")
    p.add_argument("--plant", default="sim", choices=("sim", "external"),
                   help="sim: start the simulator; external: a driver started on its own (docs/hardware.md), "
                        "use_sim_time off")
    p.add_argument("--record", type=lambda text: str(options.new_dir(text)), metavar="DIR",
                   help="record the flight into this new rosbag2 folder (MCAP)")
    p.add_argument("--visualize", action="store_true",
                   help="also start the visualizer: markers for RViz and Foxglove on <namespace>/visualization "
                        "(docs/visualization.md)")
    p.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="override one node parameter (VALUE as YAML), e.g. simulator:command_poll=0.001; "
                        "repeatable; applied after the parameter files")
    p.add_argument("--monitor", default="streams", choices=("streams", "diagnostics"),
                   help="streams: take odometry and setpoints for the error summary (default); diagnostics: "
                        "/diagnostics only, no error summary, the stack without an observer on its 100 Hz "
                        "streams (how bench/run.py measures lockstep speed); not with --plant external")
    p.add_argument("--processes", default="auto", choices=PROCESSES,
                   help="one: every node in one process on one executor, the `stack` container; separate: a "
                        "process per node; auto (default): one with the simulator, separate with --plant external "
                        "(docs/composition.md)")
    p.add_argument("--executor", default="events", choices=EXECUTORS,
                   help="every node's executor, and the container's: events (default) or single, rclpy's public "
                        "API; lean: private rclpy API, rclpy 7.1 only, not with --processes one")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object, nothing else")


def schedule_commands(args) -> None:
    """`fly`'s commands in simulated time: ``--fault`` lines to the simulator's schedule; arming and landing
    at stated ticks (``--arm-at``, then ``--duration`` later), the controller's arm_at and land_at unless
    --param sets them (with --plant external: the service calls instead)."""
    if getattr(args, "fault", None):
        from quad_sim.faults import FaultSchedule
        FaultSchedule(args.fault)                      # a bad line: one clear error, before anything starts
        if args.plant == "external":
            raise ConfigError("--fault: the simulator takes faults; with --plant external there is none")
        sim = args.overrides.setdefault("simulator", {})
        sim["faults"] = [*sim.get("faults", []), *args.fault]
    if args.plant == "external":
        if args.arm_at is not None:
            raise ConfigError("--arm-at: with --plant external the driver's clock is the wall clock; the flight "
                              "arms on the arm service once the pre-arm checks pass")
        return
    if args.arm_at is None:
        args.arm_at = ARM_AT_S
    ctl = args.overrides.setdefault("attitude_controller", {})
    ctl.setdefault("arm_at", args.arm_at)
    ctl.setdefault("land_at", ctl["arm_at"] + args.duration if ctl["arm_at"] >= 0 else -1.0)
    # Simulated time starts once this command's monitor and recorder listen too, so that they see the arming.
    sim = args.overrides.setdefault("simulator", {})
    if "wait_for_subscribers" not in sim:
        listened = stack_file()["nodes"]["simulator"].get("params", {}).get("wait_for_subscribers", [])
        counts = dict.fromkeys(listened, 1)
        counts["/diagnostics"] = counts.get("/diagnostics", 0) + 1          # the monitor
        if args.monitor == "streams":
            counts["odom"] = counts.get("odom", 0) + 1
        if getattr(args, "record", None):                                   # the recorder takes them all
            counts = {topic: n + 1 for topic, n in counts.items()}
        sim["wait_for_subscribers"] = [f"{topic}:{n}" for topic, n in counts.items()]
    if getattr(args, "record", None) and "wait_for_graph" not in ctl:
        # ... and no IMU sample is answered before the recorder takes the commands (the simulator is the other).
        waited = stack_file()["nodes"]["attitude_controller"].get("params", {}).get("wait_for_graph", [])
        ctl["wait_for_graph"] = [*waited, "command/motor_speed:2"]
