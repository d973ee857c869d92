"""The offline commands' scenario arguments, one syntax: `simulate`, `compare`, `sweep` and `tune` build theirs here.

The options are `fly`'s where they mean the same (``--vehicle``, ``--gains``, ``--rotors``,
``--truth``, ``--seed``, ``--param NODE:NAME=VALUE``), so a flight found offline is flown over ROS
by the same command line. A ``--param`` names a node parameter as the node takes it; an offline
flight honours those that shape the flight (:data:`OFFLINE_PARAMS`) and says so of any other.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError, Param, package_share, read_param_file, validate
from quad_sim.runtime import PLANT_SCHEMA
from quad_sim.sensors import SensorConfig, load_sensor_config
from quad_sim.vehicle import RotorSet, Vehicle, load_vehicle

from ..control.gains import GAIN_SCHEMA, gains_file, load_gains
from ..control.safety import SAFETY_SCHEMA
from ..mission.geofence import FENCE_SCHEMA
from ..mission.tracker import TRACKER_SCHEMA
from ..rotors.identification import load_rotor_model
from ..stack import options
from ..stack.parameters import CONTROLLER_NODE_SCHEMA
from .paper import MONTE_CARLO_SPREAD, draw_rotor_sets
from .simulation import Scenario

MONTE_CARLO_SPREAD_PCT = MONTE_CARLO_SPREAD * 100     # default width of a random rotor set [+-%]


def _named(schema, *names) -> tuple[Param, ...]:
    return tuple(p for p in schema if p.name in names)


# What an offline flight takes from each node's parameters; the rest (pacing, frames, priorities) shape
# a ROS process, not the flight.
OFFLINE_PARAMS: dict[str, tuple[Param, ...]] = {
    "attitude_controller": GAIN_SCHEMA + SAFETY_SCHEMA + _named(CONTROLLER_NODE_SCHEMA, "imu_rate"),
    "simulator": tuple(p for p in PLANT_SCHEMA if p.name.startswith("sensors."))
    + _named(PLANT_SCHEMA, "physics_rate"),
    "position_tracker": TRACKER_SCHEMA + FENCE_SCHEMA,
}


def add_arguments(p, duration: float | None = 30.0, duration_help: str = "") -> None:
    """The scenario's options, shared by `simulate`, `compare`, `sweep` and `tune`."""
    from ..stack.description import stack_argument
    stack_argument("vehicle").add_to(p)           # as `fly` takes them; the plant's rotors and gains differ below
    p.add_argument("--gains", metavar="NAME|PATH",
                   help="controller gains file: a shipped name (large, small, default) or a path (default: the "
                        "one named like the vehicle, else the default gains)")
    stack_argument("model").add_to(p)
    truth = p.add_mutually_exclusive_group()         # offline either a rotor set or a truth file, never both
    truth.add_argument("--rotors", metavar="SET",
                       help="the plant's rotor set, from the vehicle file (default: nonidentical)")
    truth.add_argument("--truth", metavar="FILE", type=Path,
                       help="identified-coefficients YAML as the plant's rotor truth instead of a rotor set")
    p.add_argument("--spread", type=options.number(0.0, 50.0), default=None, metavar="PCT",
                   help="random rotor sets: each k_i and alpha_i uniform within +-PCT %% of the truth's "
                        f"(montecarlo and sweep draws; default {MONTE_CARLO_SPREAD_PCT:g})")
    p.add_argument("--duration", type=options.number(5.0, 3600.0, low_open=True, unit="s"), default=duration,
                   help=f"flight time [s] (default: {duration_help or f'{duration:g}'})")
    stack_argument("seed").add_to(p)
    p.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="override a node parameter as `fly` does (VALUE as YAML), e.g. "
                        "attitude_controller:gains.smc_oc.C=[0,0,0,0] or simulator:sensors.angle_noise_deg=0; "
                        "repeatable; offline: the controller's gains, safety and imu_rate, the simulator's "
                        "sensors.* and physics_rate, the tracker's mission parameters")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object, nothing else")


@dataclass
class ScenarioArgs:
    """What the options resolved to: the base scenario, the random-draw spread, and what was read."""

    scenario: Scenario
    spread: float                               # fraction, e.g. 0.05
    rotors: str                                 # the truth's name: a rotor set, or the truth file
    overrides: dict = field(default_factory=dict)   # {node: {parameter: value}} from --param
    explicit_truth: bool = False                     # --rotors or --truth given

    @property
    def draw_base(self) -> Scenario:
        """The scenario random rotor sets are drawn around: the truth given, else the nominal rotors (the
        paper's Monte Carlo study)."""
        return self.scenario if self.explicit_truth else self.scenario.with_(truth=None)

    @property
    def tracker(self) -> dict:
        """The position tracker's parameters (config/tracker.yaml, then --param), read when a study needs them."""
        return tracker_params(self.overrides.get("position_tracker"))

    def draws(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``count`` random rotor sets (k, alpha), each coefficient uniform within +-spread of the truth's."""
        return draw_rotor_sets(self.draw_base.truth or self.scenario.vehicle.nominal, self.spread, count, rng)


def offline_overrides(items: list[str]) -> dict[str, dict]:
    """``--param`` items as {node: {name: value}}, each checked against what an offline flight takes."""
    from ..stack.description import parse_overrides
    out = parse_overrides(items)
    for node, values in out.items():
        if node not in OFFLINE_PARAMS:
            raise ConfigError(f"--param {node}:...: an offline flight has no {node} (it takes "
                              f"{', '.join(OFFLINE_PARAMS)})")
        schema = {p.name: p for p in OFFLINE_PARAMS[node]}
        for name, value in values.items():
            if name not in schema:
                near = sorted(n for n in schema if n.split(".")[0] == name.split(".")[0]) or sorted(schema)
                raise ConfigError(f"--param {node}:{name}: not a parameter an offline flight takes from {node} "
                                  f"(such as: {', '.join(near[:12])})")
            try:
                values[name] = schema[name].check(value)
            except ConfigError as exc:
                raise ConfigError(f"--param {node}:{name}={value!r}: {exc}") from None
    return out


def _sensors(overrides: dict) -> SensorConfig:
    base = load_sensor_config()
    if not overrides:
        return base
    return SensorConfig.from_values({**base.__dict__, **{k.removeprefix("sensors."): v for k, v in overrides.items()
                                                         if k.startswith("sensors.")}})


def controller_imu_rate(gains_path) -> float:
    """The controller node's ``imu_rate`` as it would start with this gains file: the file's, else the
    parameter's default. Offline the controller integrates at it, as the node does."""
    from quad_sim.config import config_path
    pf = read_param_file(config_path("controllers", str(gains_path)), ["attitude_controller"])
    rate = next(p for p in CONTROLLER_NODE_SCHEMA if p.name == "imu_rate")
    return rate.check(pf.values["imu_rate"]) if "imu_rate" in pf.values else rate.default


def tracker_params(overrides: dict | None = None) -> dict:
    """The tracker's parameters as the node takes them: config/tracker.yaml, then ``overrides``."""
    pf = read_param_file(package_share() / "config" / "tracker.yaml", ["position_tracker"])
    values = validate(TRACKER_SCHEMA + FENCE_SCHEMA, {**pf.values, **(overrides or {})}, pf.where,
                      allow_unknown=True)
    from ..stack.parameters import check_tracker
    check_tracker(values)
    return values


def scenario_args(args, law: str = "smc_oc") -> ScenarioArgs:
    """The base scenario the options describe (each study varies it)."""
    vehicle: Vehicle = load_vehicle(args.vehicle)
    overrides = offline_overrides(getattr(args, "param", []))
    ctl = overrides.get("attitude_controller", {})
    sim = overrides.get("simulator", {})
    gains_path = args.gains or gains_file(vehicle.name)
    gains = load_gains(gains_path, {k: v for k, v in ctl.items() if k in {p.name for p in GAIN_SCHEMA}})
    imu_rate = ctl.get("imu_rate", controller_imu_rate(gains_path))
    safety = {k: v for k, v in ctl.items() if k in {p.name for p in SAFETY_SCHEMA}} or None
    model = load_rotor_model(args.model) if args.model else None
    if getattr(args, "truth", None):
        truth: RotorSet = load_rotor_model(args.truth)
        rotors = str(args.truth)
    else:
        rotors = getattr(args, "rotors", None) or "nonidentical"
        truth = vehicle.rotor_set(rotors)
    if not 5.0 < args.duration <= 3600:
        raise ConfigError(f"--duration: expected more than 5 s (the steady window starts at 5 s) and at most "
                          f"3600 s, got {args.duration:g}")
    spread = MONTE_CARLO_SPREAD_PCT if getattr(args, "spread", None) is None else args.spread
    if not 0.0 <= spread <= 50.0:
        raise ConfigError(f"--spread: expected 0 to 50 (percent), got {spread:g}")
    sensors = _sensors(sim)
    scn = Scenario(vehicle, gains, law, truth=truth, model=model, sensors=sensors, duration=args.duration,
                   seed=args.seed, physics_rate=sim.get("physics_rate", 1000.0), safety=safety,
                   control_rate=imu_rate)
    if "position_tracker" in overrides:
        tracker_params(overrides["position_tracker"])          # checked now, before any flight
    explicit = getattr(args, "truth", None) is not None or getattr(args, "rotors", None) is not None
    return ScenarioArgs(scn, spread / 100.0, rotors, overrides, explicit)


def with_spread_truth(k: ScenarioArgs) -> ScenarioArgs:
    """`simulate --spread`: the plant flies one random rotor set (seeded), drawn around the truth."""
    kk, aa = k.draws(1, np.random.default_rng(k.scenario.seed))
    centre = k.rotors if k.explicit_truth else "nominal"
    return replace(k, scenario=k.scenario.with_(truth=RotorSet(kk[0], aa[0])),
                   rotors=f"{centre} +-{k.spread * 100:g}% (seed {k.scenario.seed})")
