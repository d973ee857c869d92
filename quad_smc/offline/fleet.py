"""A fleet flown offline: every vehicle of a fleet file through the closed loop, in this process.

Each vehicle flies its own :class:`~quad_smc.offline.simulation.Scenario`: its vehicle file, rotor truth,
gains, law and mission (relative to its start), and its own noise stream (the fleet's seed and its name,
:func:`quad_smc.stack.fleet.noise_seed`). The plant's rows never mix (``quad_sim.dynamics.Plant``) and each
vehicle draws from its own generator (``quad_sim.sensors.Sensors``), so a vehicle's flight is the same,
bit for bit, alone or beside others, and adding a vehicle changes no other vehicle's trace.

The vehicles fly side by side, one control step (IMU period) each in turn: after every step the smallest
distance between any two (true positions) is taken; below the fleet's ``min_separation`` every tracker holds
where its vehicle is and the flight fails naming the pair. Missions whose straight segments would come
that close are refused before the flight (:func:`quad_smc.stack.fleet.crossing`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import RotorSet, load_vehicle

from ..control.gains import gains_file, load_gains
from ..rotors.identification import load_rotor_model
from quad_sim.config import ConfigError
from quad_sim.dynamics import POS

from ..stack.fleet import Fleet, FleetVehicle, crossing
from .paper import draw_rotor_sets
from .scenario_args import controller_imu_rate, tracker_params
from .simulation import Flight, Outcome, Scenario


@dataclass(frozen=True)
class Separation:
    """The closest two vehicles came: ``distance_m`` between ``pair`` at ``at_s`` (simulated)."""

    distance_m: float
    pair: tuple[str, str] | None
    at_s: float


@dataclass
class FleetFlight:
    fleet: Fleet
    scenarios: list[Scenario]
    outcomes: list[Outcome]
    truths: list[str]                     # what each plant flew: its rotor set, truth file, or draw
    separation: Separation                # the closest approach of the whole flight
    breach: Separation | None = None      # the first step closer than min_separation: every tracker held

    @property
    def breached(self) -> bool:
        return self.breach is not None


def truth_of(fv: FleetVehicle, vehicle) -> tuple[RotorSet, str]:
    """A vehicle's rotor truth and its name: the rotor set or truth file, or a draw around it from the
    vehicle's own stream (``rotor_spread`` > 0)."""
    truth = load_rotor_model(fv.truth_file) if fv.truth_file else vehicle.rotor_set(fv.rotor_set)
    name = fv.truth_file or fv.rotor_set
    if fv.rotor_spread > 0:
        k, alpha = draw_rotor_sets(truth, fv.rotor_spread / 100.0, 1, np.random.default_rng((*fv.seed, 1)))
        truth, name = RotorSet(k[0], alpha[0]), f"{name} +-{fv.rotor_spread:g}% ({fv.name}'s draw)"
    return truth, name


def mission_params(fv: FleetVehicle) -> dict:
    """The vehicle's tracker parameters: config/tracker.yaml with its mission, its points in odom."""
    names = [name for name, _ in fv.waypoints]
    relative = {"mission": fv.mission, "hover_position": list(fv.hover), "waypoints.names": names,
                **{f"waypoints.{a}": [p[i] for _, p in fv.waypoints] for i, a in enumerate("xyz")},
                "yaw_deg": fv.start[2]}
    params = tracker_params(relative)            # checked as the node checks them: relative to the take-off
    params["hover_position"] = fv.absolute(fv.hover)
    for i, axis in enumerate("xy"):
        params[f"waypoints.{axis}"] = [p[i] + fv.start[i] for _, p in fv.waypoints]
    return params


def scenario_of(fv: FleetVehicle, duration: float) -> tuple[Scenario, str]:
    """The vehicle's flight, and what its plant's rotors are."""
    vehicle = load_vehicle(fv.vehicle)
    gains_path = fv.gains or gains_file(vehicle.name)
    truth, truth_name = truth_of(fv, vehicle)
    scn = Scenario(vehicle, load_gains(gains_path), fv.controller, truth=truth, sensors=load_sensor_config(),
                   duration=duration, seed=fv.seed, control_rate=controller_imu_rate(gains_path), faults=fv.faults,
                   tracker=mission_params(fv), start_xy=fv.start[:2],
                   initial_euler=(0.0, 0.0, math.radians(fv.start[2])))
    return scn, truth_name


def closest_approach(names: list[str], t: np.ndarray, positions: np.ndarray) -> Separation:
    """The smallest distance between any two vehicles over ``positions`` (steps, V, 3) at times ``t``."""
    best = Separation(math.inf, None, 0.0)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            d = np.linalg.norm(positions[:, i] - positions[:, j], axis=1)
            k = int(np.argmin(d))
            if d[k] < best.distance_m:
                best = Separation(float(d[k]), (names[i], names[j]), float(t[k]))
    return best


def fly_fleet(fleet: Fleet, duration: float = 40.0, mission: str | None = None) -> FleetFlight:
    """Fly every vehicle for ``duration`` s (simulated), side by side; ``mission`` replaces every vehicle's.
    Missions that would cross are a ConfigError, before anything flies."""
    if mission is not None:
        fleet = replace(fleet, vehicles=tuple(replace(v, mission=mission) for v in fleet.vehicles))
    refusal = crossing(fleet)
    if refusal:
        raise ConfigError(f"{fleet.source}: {refusal}")
    built = [scenario_of(fv, duration) for fv in fleet.vehicles]
    flights = [Flight(scn, record=True) for scn, _ in built]
    names, t, closest, breach = fleet.names, [], [], None
    while not all(f.done for f in flights):
        for f in flights:
            f.step()
        t.append(flights[0].sim.t_ns / 1e9)
        closest.append(np.stack([f.sim.state[0, POS] for f in flights]))
        if breach is None and len(flights) > 1:
            s = closest_approach(names, np.array(t[-1:]), closest[-1][None])
            if s.distance_m < fleet.min_separation:
                breach = s
                why = (f"separation: {s.pair[0]} and {s.pair[1]} within {s.distance_m:.2f} m "
                       f"(min_separation {fleet.min_separation:g} m)")
                for f in flights:
                    f.trk.hold(why)
    separation = closest_approach(names, np.array(t), np.array(closest))
    return FleetFlight(fleet, [s for s, _ in built], [f.outcome() for f in flights], [n for _, n in built],
                       separation, breach)


def summary(flight: FleetFlight) -> dict:
    """What `simulate --fleet --json` prints: a ``vehicles`` list (the single flight's keys per vehicle,
    with ``name``) and the fleet's line."""
    vehicles = []
    for fv, scn, out, truth in zip(flight.fleet.vehicles, flight.scenarios, flight.outcomes, flight.truths):
        r = out.results[0]
        arrivals = [a.__dict__ for a in out.tracker.mission.arrivals[0]]
        expected = len(fv.waypoints) if scn.tracker["mission"] == "waypoints" else 0
        vehicles.append({"name": fv.name, "vehicle": scn.vehicle.name, "controller": scn.law, "rotors": truth,
                         "mission": scn.tracker["mission"], "start": list(fv.start), **r, "waypoints": arrivals,
                         "mission_done": len(arrivals) >= expected,
                         "final_position_m": out.trace.position[-1, 0].tolist()})
    s, b = flight.separation, flight.breach
    ok = all(v["stable"] and v["mission_done"] for v in vehicles) and not flight.breached
    failure = ""
    if b is not None:
        failure = (f"separation breached: {b.pair[0]} and {b.pair[1]} came within {b.distance_m:.2f} m at "
                   f"{b.at_s:.2f} s (min_separation {flight.fleet.min_separation:g} m); every tracker held")
    elif not ok:
        failure = "; ".join(f"{v['name']}: " + ("unstable" if not v["stable"] else "mission not done")
                            for v in vehicles if not (v["stable"] and v["mission_done"]))
    return {"ok": ok, "failure": failure, "fleet": flight.fleet.source, "seed": flight.fleet.seed,
            "duration_s": flight.scenarios[0].duration, "vehicles": vehicles,
            "min_separation_m": flight.fleet.min_separation,
            "closest_approach_m": s.distance_m if s.pair else None,
            "closest_pair": list(s.pair) if s.pair else [], "closest_at_s": s.at_s,
            "separation_checked": "before the flight: the straight segments between each vehicle's targets; in "
                                  "flight: the true positions after every control step"}
