"""Fleet files: several vehicles in one simulator, each with its rotors, controller and mission.

::

    fleet:
      seed: 0                  # each vehicle's noise: its own stream from this seed and its name
      min_separation: 0.5      # [m] closer than this, two vehicles have breached their separation
      vehicles:
        - name: large          # its namespace: a ROS name ([a-z][a-z0-9_]*), unique in the fleet
          vehicle: large       # a vehicle file (shipped name or path)
          rotor_set: nonidentical    # the plant's truth: a rotor set of the vehicle file ...
          truth_file: ""       # ... or an identified-coefficients YAML instead
          rotor_spread: 0      # [%] > 0: a random rotor set within +-spread of that truth, its own draw
          start: [0, 0, 0]     # x, y [m] in odom, yaw [deg]; on the ground
          controller: smc_oc   # pid, smc, adaptive_smc, smc_oc
          gains: ""            # a gains file ("": the one named like the vehicle, else the default gains)
          mission: waypoints   # hover, waypoints or none
          hover: [0, 0, 1]     # hover point relative to the start [m]
          waypoints: []        # the waypoints relative to the start: [{id: A, x: 1.5, y: 0, z: 1}, ...]
          path: ""             # ... or a path file (config/paths) whose poses, relative to the start, they
                               # are; neither: the tracker's A-D, relative to the start
          faults: []           # its fault schedule, as the simulator's faults parameter (docs/safety.md)

Points are relative to each vehicle's start, so one mission flies the same shape wherever a vehicle
stands. A mistake is a :class:`~quad_sim.config.ConfigError` naming the file, the line and what was
expected; nothing is flown before the whole file has been read.
"""
from __future__ import annotations

import re
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from quad_sim.config import ConfigError, Param, check_yaml, config_path, note_read, read_text
from quad_sim.faults import FaultSchedule

from ..control.laws import CONTROLLERS
from ..mission.paths import read_path_file, read_poses
from ..mission.tracker import MISSIONS

FLEET_SCHEMA = (
    Param("seed", "int", 0, "seed of the fleet's noise: each vehicle draws its own stream from it and its name",
          low=0, high=2**31 - 1),
    Param("min_separation", "float", 0.5, "two vehicles closer than this have breached their separation [m]",
          low=0.0, high=100.0),
    Param("vehicles", "list", None, "the vehicles, one mapping each"),
)
VEHICLE_SCHEMA = (
    Param("name", "str", None, "the vehicle's name and namespace: [a-z][a-z0-9_]*, unique in the fleet"),
    Param("vehicle", "str", None, "vehicle file: shipped name (large, small, micro, heavy) or path"),
    Param("rotor_set", "str", "nonidentical", "the plant's rotor truth: a rotor set of the vehicle file"),
    Param("truth_file", "str", "", "identified-coefficients YAML to use as the truth instead of rotor_set"),
    Param("rotor_spread", "float", 0.0, "> 0: the truth is a random rotor set within +-spread of it, drawn "
          "from the vehicle's own stream [%]", low=0.0, high=50.0),
    Param("start", "float[]", [0.0, 0.0, 0.0], "start x, y in odom [m] and yaw [deg], on the ground",
          low=-1e4, high=1e4, length=3),
    Param("controller", "str", "smc_oc", "the attitude law", choices=CONTROLLERS),
    Param("gains", "str", "", "gains file: shipped name or path (\"\": named like the vehicle, else default)"),
    Param("mission", "str", "waypoints", "hover, waypoints (the path) or none (hold on the ground)",
          choices=MISSIONS),
    Param("hover", "float[]", [0.0, 0.0, 1.0], "hover point relative to the start [m]", low=-1e4, high=1e4,
          length=3),
    Param("waypoints", "list", [], "the waypoints relative to the start, a list of {id, x, y, z} [m] (none: A-D)"),
    Param("path", "str", "", "a path file whose poses, relative to the start, are the waypoints (\"\": A-D)"),
    Param("faults", "str[]", [], "the vehicle's fault schedule, as the simulator's faults parameter takes it "
          "(docs/safety.md)"),
)
NAME = re.compile(r"^[a-z][a-z0-9_]*$")
ABCD = (("A", (1.5, 0.0, 1.0)), ("B", (1.5, 1.5, 1.0)), ("C", (0.0, 1.5, 1.0)), ("D", (0.0, 0.0, 1.0)))


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a fleet, as its file gave it (points relative to ``start``)."""

    name: str
    vehicle: str
    rotor_set: str
    truth_file: str
    rotor_spread: float          # [%]
    start: tuple                 # x, y [m], yaw [deg]
    controller: str
    gains: str
    mission: str
    hover: tuple                 # relative [m]
    waypoints: tuple             # ((id, (x, y, z)), ...) relative [m]
    faults: tuple                # fault lines (quad_sim.faults)
    seed: tuple                  # the noise stream's entropy: (fleet seed, a number of the name)

    def absolute(self, point) -> list[float]:
        """A point relative to the start, in odom [m]."""
        return [point[0] + self.start[0], point[1] + self.start[1], point[2]]


@dataclass(frozen=True)
class Fleet:
    source: str
    seed: int
    min_separation: float
    vehicles: tuple[FleetVehicle, ...]

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.vehicles]

    def with_mission(self, mission: str) -> "Fleet":
        """The fleet with every vehicle flying ``mission`` (`--mission` beside `--fleet`)."""
        return replace(self, vehicles=tuple(replace(v, mission=mission) for v in self.vehicles))


def planned_path(fv: FleetVehicle) -> tuple[list[str], np.ndarray]:
    """The straight segments a vehicle's mission flies, as the tracker plans them: from its start up to the
    first target's height, then from target to target. Names and points (K, 3) in odom [m]."""
    ground = [fv.start[0], fv.start[1], 0.0]
    if fv.mission == "none":
        return ["start"], np.array([ground])
    targets = [("hover", fv.hover)] if fv.mission == "hover" else list(fv.waypoints)
    names = ["start", "takeoff", *(name for name, _ in targets)]
    points = [ground, [fv.start[0], fv.start[1], targets[0][1][2]], *(fv.absolute(p) for _, p in targets)]
    return names, np.array(points, float)


SEPARATION_CHECKED = ("before the flight: the straight segments between each vehicle's targets; in flight: the "
                      "true positions after every control step")


def crossing(fleet: Fleet) -> str:
    """Why the fleet's missions would cross, or "": two vehicles' planned segments (:func:`planned_path`)
    come closer than ``min_separation``, whenever each would fly them (the timing is not checked)."""
    paths = [planned_path(v) for v in fleet.vehicles]
    for i, (a, (names_a, pa)) in enumerate(zip(fleet.vehicles, paths)):
        for b, (names_b, pb) in zip(fleet.vehicles[i + 1:], paths[i + 1:]):
            for j in range(max(len(pa) - 1, 1)):
                for k in range(max(len(pb) - 1, 1)):
                    d = segment_distance(pa[j], pa[min(j + 1, len(pa) - 1)], pb[k], pb[min(k + 1, len(pb) - 1)])
                    if d < fleet.min_separation:
                        return (f"missions would cross: {a.name} {_segment(names_a, j)} and {b.name} "
                                f"{_segment(names_b, k)} "
                                f"come within {d:.2f} m (min_separation {fleet.min_separation:g} m; checked: the "
                                "straight segments between the targets, whatever the timing)")
    return ""


def refuse_crossing(fleet: Fleet) -> None:
    """A ConfigError naming the file when the fleet's missions would cross (:func:`crossing`), before anything
    flies."""
    refusal = crossing(fleet)
    if refusal:
        raise ConfigError(f"{fleet.source}: {refusal}")


def _segment(names: list[str], m: int) -> str:
    return f"at {names[0]}" if len(names) == 1 else f"{names[m]}->{names[m + 1]}"


def segment_distance(p0, p1, q0, q1) -> float:
    """The smallest distance between the segments p0-p1 and q0-q1 [m] (either may be a point)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a <= 1e-12 and e <= 1e-12:
        return float(np.linalg.norm(r))
    if a <= 1e-12:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1 @ r
        if e <= 1e-12:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-12 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return float(np.linalg.norm(p0 + d1 * s - (q0 + d2 * t)))


def noise_seed(seed: int, name: str) -> tuple[int, int]:
    """A vehicle's noise stream: the fleet's seed and its name, so adding or reordering vehicles leaves every
    other vehicle's noise as it was."""
    return (int(seed), zlib.crc32(name.encode()))


def load_fleet(name_or_path: str | Path) -> Fleet:
    """Read and check a fleet file (a shipped name like ``pair`` or a path)."""
    path = config_path("fleets", str(name_or_path))
    note_read(path)
    check_yaml(path)
    root = yaml.compose(read_text(path, "a fleet file (YAML)"))

    def fail(node, what: str):
        line = f":{node.start_mark.line + 1}" if node is not None else ""
        raise ConfigError(f"{path}{line}: {what}")

    top = _mapping(root, ("fleet",), "the file", fail)
    if "fleet" not in top:
        fail(root, "expected a mapping with the key 'fleet'")
    body = _mapping(top["fleet"][1], [p.name for p in FLEET_SCHEMA], "'fleet'", fail)
    seed, separation = (_value(body, p, fail, "fleet: ") for p in FLEET_SCHEMA[:2])
    if "vehicles" not in body:
        fail(top["fleet"][1], "'fleet': missing 'vehicles': expected a list of vehicles")
    entries = body["vehicles"][1]
    if not isinstance(entries, yaml.SequenceNode) or not entries.value:
        fail(entries, "'fleet.vehicles': expected a non-empty list of mappings (name, vehicle, ...)")
    vehicles, lines = [], {}
    for i, entry in enumerate(entries.value):
        where = f"vehicle {i + 1}"
        fields = _mapping(entry, [p.name for p in VEHICLE_SCHEMA], where, fail)
        v = {p.name: _value(fields, p, fail, f"{where}: ", entry) for p in VEHICLE_SCHEMA}
        if not NAME.match(v["name"]):
            fail(fields["name"][1], f"{where}: name {v['name']!r}: expected [a-z][a-z0-9_]* (a ROS namespace)")
        if v["name"] in lines:
            fail(fields["name"][1], f"{where}: name {v['name']!r} is taken by the vehicle on line {lines[v['name']]}")
        lines[v["name"]] = entry.start_mark.line + 1
        if v["truth_file"] and "rotor_set" in fields:
            fail(fields["truth_file"][0], f"{where}: give rotor_set or truth_file, not both")
        waypoints = ABCD
        if v["path"] and "waypoints" in fields:
            fail(fields["path"][0], f"{where}: give waypoints or path, not both")
        if "waypoints" in fields:
            ids, points = read_poses(fields["waypoints"][1], fail, f"{where}: waypoints")
            waypoints = tuple((i_, tuple(p)) for i_, p in zip(ids, points))
        if v["path"]:
            try:
                path_file = read_path_file(_beside(path, v["path"]))
            except ConfigError as exc:
                fail(fields["path"][1], f"{where}: path: {exc}")
            if path_file.frame != "odom":
                fail(fields["path"][1], f"{where}: path {v['path']}: frame {path_file.frame!r}: a fleet's paths "
                     "are relative to each start, in odom (frame: odom)")
            waypoints = tuple((i_, tuple(p)) for i_, p in zip(path_file.ids, path_file.points))
        for line in v["faults"]:
            try:
                FaultSchedule([line])
            except ConfigError as exc:
                fail(fields["faults"][1], f"{where}: faults: {line!r}: {exc}")
        vehicles.append(FleetVehicle(
            name=v["name"], vehicle=v["vehicle"], rotor_set=v["rotor_set"],
            truth_file=str(_beside(path, v["truth_file"])) if v["truth_file"] else "",
            rotor_spread=v["rotor_spread"], start=tuple(v["start"]), controller=v["controller"],
            gains=v["gains"], mission=v["mission"], hover=tuple(v["hover"]), waypoints=waypoints,
            faults=tuple(v["faults"]), seed=noise_seed(seed, v["name"])))
    return Fleet(str(path), seed, separation, tuple(vehicles))


def _beside(fleet_path: Path, name: str) -> Path:
    """A file the fleet names: absolute, or relative to the fleet file's folder."""
    p = Path(name)
    return p if p.is_absolute() else fleet_path.parent / p


def _mapping(node, known, what: str, fail) -> dict:
    if not isinstance(node, yaml.MappingNode):
        fail(node, f"{what}: expected a mapping (keys: {', '.join(known)})")
    entries = {}
    for key, value in node.value:
        if key.value not in known:
            fail(key, f"{what}: unknown key '{key.value}' (known: {', '.join(known)})")
        if key.value in entries:
            fail(key, f"{what}: '{key.value}' given twice")
        entries[key.value] = (key, value)
    return entries


def _value(entries: dict, param: Param, fail, what: str, parent=None):
    if param.name not in entries:
        if param.default is None:
            fail(parent, f"{what}missing '{param.name}': {param.description}")
        return param.default
    node = entries[param.name][1]
    if param.kind == "list":
        return node
    value = yaml.safe_load(yaml.serialize(node))
    try:
        return param.check(value)
    except ConfigError as exc:
        fail(node, f"{what}{exc} ({param.description})")


# ------------------------------------------------------------------ the fleet's stack
def mission_overrides(fv: FleetVehicle, mission: str | None = None) -> dict:
    """The vehicle's position-tracker parameters the fleet sets: its mission (or ``mission``) with its points in
    odom (relative to its start in the file), its yaw the start's."""
    names = [name for name, _ in fv.waypoints]
    return {"mission": mission or fv.mission, "hover_position": fv.absolute(fv.hover), "waypoints.names": names,
            **{f"waypoints.{a}": [fv.absolute(p)[i] for _, p in fv.waypoints] for i, a in enumerate("xyz")},
            "yaw_deg": fv.start[2]}
