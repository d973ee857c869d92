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
from collections.abc import Callable
from dataclasses import dataclass, field, make_dataclass, replace
from pathlib import Path

import yaml

from quad_sim.config import ConfigError, config_path, package_share
from quad_sim.vehicle import load_vehicle

from ..control.gains import gains_file, load_gains
from ..mission.tracker import MISSIONS
from . import options
from .names import CONTAINER, CONTROLLERS, EXECUTORS, PROCESSES, node_module

DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")   # ROS_AUTOMATIC_DISCOVERY_RANGE


@dataclass(frozen=True)
class Argument:
    """One argument of the stack: `fly --NAME` (``_`` as ``-``), the launch argument ``NAME:=``, and a field of
    :class:`StackArgs`. ``default`` is typed (a flag's is False; None: not given); ``help`` serves both."""

    name: str
    default: object
    help: str
    choices: tuple = ()
    metavar: str | None = None
    type: Callable | None = None       # how `fly` reads the option (argparse); launch strings by ``default``'s type

    @property
    def flag(self) -> bool:
        return isinstance(self.default, bool)

    @property
    def launch_default(self) -> str:
        """The default as a launch argument's string ("" for none)."""
        return "" if self.default is None else str(self.default).lower() if self.flag else str(self.default)

    def from_string(self, text: str | None):
        """A launch argument's string as this argument's value; "" or None for the default."""
        if text is None or text == "":
            return self.default
        if self.flag:
            if text.lower() not in ("true", "false"):
                raise ConfigError(f"{self.name}: expected true or false, got {text!r}")
            return text.lower() == "true"
        if isinstance(self.default, int):
            try:
                return int(text)
            except ValueError:
                raise ConfigError(f"{self.name}: expected an integer, got {text!r}") from None
        if self.choices and text not in self.choices:
            raise ConfigError(f"{self.name}: expected {' or '.join(self.choices)}, got {text!r}")
        return text

    def add_to(self, parser) -> None:
        """This argument as `fly`'s option ``--NAME``."""
        option = "--" + self.name.replace("_", "-")
        if self.flag:
            parser.add_argument(option, action="store_true", help=self.help)
            return
        shown = "" if self.default is None else f" (default: {self.default})"
        parser.add_argument(option, default=self.default, choices=self.choices or None, metavar=self.metavar,
                            type=self.type, help=self.help + shown)


# The stack's arguments, said once: `fly`'s options, the launch file's arguments and StackArgs come from here.
STACK_ARGUMENTS = (
    Argument("vehicle", "large", "vehicle file: large, small, micro, heavy or a path", metavar="NAME|PATH"),
    Argument("rotors", "nonidentical", "the simulator's rotor set (of the vehicle file)", metavar="SET"),
    Argument("truth", None, "identified-coefficients YAML as the simulator's rotor truth (instead of rotors)",
             metavar="PATH"),
    Argument("controller", "smc_oc", "the control law", choices=CONTROLLERS),
    Argument("gains", None, "controller parameter file (default: config/controllers/<vehicle name>.yaml, else "
                            "config/controllers/default.yaml)", metavar="PATH"),
    Argument("model", None, "identified rotor coefficients for the controller's mixer", metavar="PATH"),
    Argument("mission", None, "hover at the tracker's hover point (the default), the waypoints A-D, or none: "
                              "armed on the ground, waiting for actions (quad-smc takeoff, goto, follow, land); with "
                              "a fleet: every vehicle's mission instead of the fleet file's", choices=MISSIONS),
    Argument("fleet", None, "a fleet file (config/fleets: pair, four, or a path): every vehicle of it in the fleet's "
                            "simulator, a controller and a tracker per vehicle under /<name> (docs/fleet.md); the "
                            "file gives what vehicle, rotors, truth, controller, gains and seed give one vehicle",
             metavar="NAME|PATH"),
    Argument("seed", 0, f"the simulator's seed, 0 to {options.SEED_MAX}: same seed, same flight", type=options.seed),
    Argument("plant", "sim", "sim: start the simulator; external: a driver started on its own (docs/hardware.md), "
                             "use_sim_time off", choices=("sim", "external")),
    Argument("real_time", False, "the simulator steps on the wall clock instead of in lockstep"),
    Argument("namespace", "/quad", "namespace of the vehicle's nodes", type=options.namespace),
    Argument("record", None, "record the flight into this new rosbag2 folder (MCAP)", metavar="DIR",
             type=lambda text: str(options.new_dir(text))),
    Argument("visualize", False, "also start the visualizer: markers for RViz and Foxglove on "
                                 "<namespace>/visualization (docs/visualization.md)"),
    Argument("processes", "auto", "one: every node in one process on one executor (the `stack` container); "
                                  "separate: a process per node; auto: one with the simulator, separate with plant "
                                  "external (docs/composition.md)", choices=PROCESSES),
    Argument("executor", "events", "every node's executor, and the container's: events or single (rclpy's)",
             choices=EXECUTORS),
)
ARGUMENTS = tuple((a.name, a.launch_default, a.help) for a in STACK_ARGUMENTS)    # the launch file's declarations


def stack_argument(name: str) -> Argument:
    """The stack's argument ``name``, for a command that takes it as `fly` does."""
    return next(a for a in STACK_ARGUMENTS if a.name == name)


class _Stack:
    """What :class:`StackArgs` knows besides its fields."""

    @property
    def one_process(self) -> bool:
        """Whether the nodes share one process. auto: with the simulator, for speed; beside a real plant each
        node keeps its own, so that one failing leaves the controller's failsafes to land (composition.md)."""
        return self.processes == "one" or (self.processes == "auto" and self.plant == "sim")

    @classmethod
    def from_strings(cls, values: dict[str, str]) -> "StackArgs":
        """From launch arguments (strings; "" for none), each checked as its argument says."""
        return cls(**{a.name: a.from_string(values.get(a.name)) for a in STACK_ARGUMENTS})


StackArgs = make_dataclass(
    "StackArgs", [(a.name, object, a.default) for a in STACK_ARGUMENTS]
    + [("overrides", dict, field(default_factory=dict))], bases=(_Stack,))
StackArgs.__doc__ = ("The stack's arguments (STACK_ARGUMENTS) and per-node overrides, {node: {parameter: value}}, "
                     "applied last.")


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
        return node_module(self.executable)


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
    """The nodes the arguments ask for, in start order (a fleet's: ``quad_smc.stack.fleet.describe_fleet``)."""
    if args.fleet:
        from .fleet import load_fleet
        return describe_fleet(load_fleet(args.fleet), args)
    stack, cfg = stack_file(), package_share() / "config"
    vehicle = _vehicle(args.vehicle)
    gains = _path(args.gains) or str(gains_file(load_vehicle(vehicle).name))
    sim_time = args.plant == "sim"
    own = {
        "simulator": {"vehicle": vehicle, "rotor_set": args.rotors, "seed": args.seed,
                      "lockstep": not args.real_time, **({"truth_file": _path(args.truth)} if args.truth else {})},
        "attitude_controller": {"vehicle": vehicle, "controller": args.controller,
                                **({"model_file": _path(args.model)} if args.model else {})},
        "position_tracker": {"mission": args.mission or "hover"},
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


def describe_fleet(fleet, args: "StackArgs") -> list[NodeLaunch]:
    """The fleet's nodes, in start order: one ``fleet_simulator`` for every vehicle, then per vehicle its
    controller and its tracker under ``/<name>``, each as the stack description gives one vehicle's
    (``describe``), with the vehicle's file, gains, law and mission (``args.mission``, when given, instead);
    ``args`` (StackArgs) the rest, its overrides applied to every vehicle's nodes. A ``timeseries`` given to
    the simulator or the controllers names a folder: ``<name>_simulator.npz`` and ``<name>_controller.npz``.
    ``visualize``: a visualizer per vehicle under its name; ``record``: one recorder of every vehicle's topics."""
    from .fleet import mission_overrides
    from .parameters import FLEET_GIVES
    if args.plant != "sim":
        raise ConfigError("a fleet flies in the fleet's simulator: plant external is one vehicle's driver")
    nodes, simulator = [], None
    for fv in fleet.vehicles:
        tracker = {**args.overrides.get("position_tracker", {}), **mission_overrides(fv, args.mission)}
        own = replace(args, fleet=None, vehicle=fv.vehicle, controller=fv.controller, gains=fv.gains or None,
                      mission=args.mission or fv.mission, namespace=f"/{fv.name}",
                      overrides={**args.overrides, "position_tracker": tracker})
        described = describe(own)
        own_simulator = next(n for n in described if n.name == "simulator")
        simulator = simulator or own_simulator         # the first vehicle's, every vehicle's lockstep inputs
        simulator.params["lockstep_inputs"] = list(dict.fromkeys([*simulator.params.get("lockstep_inputs", []),
                                                                  *own_simulator.params.get("lockstep_inputs", [])]))
        for node in described:
            if node.name in ("attitude_controller", "position_tracker", "visualizer"):
                if node.params.get("timeseries"):       # in a fleet it names a folder: a file per vehicle
                    node.params["timeseries"] = str(Path(node.params["timeseries"]) / f"{fv.name}_controller.npz")
                nodes.append(replace(node, name=f"{fv.name}_{node.name}"))
            elif node.name == "recorder" and not any(n.name == "recorder" for n in nodes):
                node.params["topics"] = [*(f"/{v.name}/" for v in fleet.vehicles), "/clock", "/diagnostics"]
                nodes.append(replace(node, namespace="/"))
    params = {k: v for k, v in simulator.params.items() if k not in FLEET_GIVES}
    listened = params.pop("wait_for_subscribers", [])
    params["wait_for_subscribers"] = list(dict.fromkeys(topic if topic.startswith("/") else f"/{fv.name}/{topic}"
                                                        for fv in fleet.vehicles for topic in listened))
    params["fleet"] = str(Path(fleet.source).resolve())
    fleet_sim = NodeLaunch("fleet_simulator", "fleet_simulator", "/", simulator.params_files, params)
    return [fleet_sim, *nodes]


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
    if args.fleet:                      # the fleet file and each of its vehicles' files
        from .fleet import load_fleet
        fleet = load_fleet(args.fleet)
        files += [Path(fleet.source)] + [config_path("vehicles", _vehicle(v.vehicle)) for v in fleet.vehicles]
    else:
        files.append(config_path("vehicles", _vehicle(args.vehicle)))
    files += [Path(f) for f in (args.truth, args.model) if f]
    return list(dict.fromkeys(f.resolve() for f in files))


def name_config(files, summary: dict) -> None:
    """Name the config files read in ``summary``; say on stderr when the checkout holds another version."""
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
    values.update({"mission": args.mission or "hover", **args.overrides.get("position_tracker", {})})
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
        cmds[CONTAINER] = [sys.executable, "-m", node_module(CONTAINER),
                           *container_arguments(*map(list, zip(*hosted)), described.executor)]
    for node, path in zip(nodes, files):
        if node.observer or not described.one_process:
            cmds[node.name] = [sys.executable, "-m", node.module, *ros_arguments(node, path)]
    return cmds


def stack_args(args) -> StackArgs:
    """`fly`'s parsed options as the stack's arguments."""
    return StackArgs(**{a.name: getattr(args, a.name, a.default) for a in STACK_ARGUMENTS}, overrides=args.overrides)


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
    """`quad-smc fly`'s options: the stack's arguments (STACK_ARGUMENTS), then the flight's own: when it arms
    and for how long, its faults, how it is watched."""
    for argument in STACK_ARGUMENTS:
        argument.add_to(p)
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
    p.add_argument("--domain", type=options.domain, default=None,
                   help="ROS domain id (default: a random one; with --plant external, your driver's)")
    p.add_argument("--discovery-range", choices=DISCOVERY_RANGES,
                   default="LOCALHOST", help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes and the monitor "
                                             "(default: LOCALHOST; SUBNET for a driver on another computer)")
    p.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="override one node parameter (VALUE as YAML), e.g. simulator:command_poll=0.001; "
                        "repeatable; applied after the parameter files")
    p.add_argument("--monitor", default="streams", choices=("streams", "diagnostics"),
                   help="streams: take odometry and setpoints for the error summary (default); diagnostics: "
                        "/diagnostics only, no error summary, the stack without an observer on its 100 Hz "
                        "streams (how bench/run.py measures lockstep speed); not with --plant external")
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
