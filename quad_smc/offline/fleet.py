"""A fleet flown offline: every vehicle of a fleet file through the closed loop, in this process.

Each vehicle flies its own :class:`~quad_smc.offline.simulation.Scenario`: its vehicle file, rotor truth,
gains, law and mission (relative to its start), and its own noise stream (the fleet's seed and its name,
:func:`quad_smc.stack.fleet.noise_seed`). The plant's rows never mix (``quad_sim.dynamics.Plant``) and each
vehicle draws from its own generator (``quad_sim.sensors.Sensors``), so a vehicle's flight is the same,
bit for bit, alone or beside others, and adding a vehicle changes no other vehicle's trace.

The vehicles fly side by side, one control step (IMU period) each in turn, their plants one batch
(``quad_sim.runtime.FleetRuntime``), as the fleet's simulator node steps them: after every step the smallest
distance between any two (true positions) is taken; below the fleet's ``min_separation`` every tracker holds
where its vehicle is and the flight fails naming the pair. Missions whose straight segments would come
that close are refused before the flight (:func:`quad_smc.stack.fleet.crossing`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_sim.dynamics import POS
from quad_sim.runtime import FleetRuntime, SimRuntime
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import RotorSet, load_vehicle

from ..control.gains import gains_file, load_gains
from ..mission.geofence import FENCE_DEFAULTS
from ..rotors.identification import load_rotor_model
from ..stack.fleet import SEPARATION_CHECKED, Fleet, FleetVehicle, mission_overrides, refuse_crossing
from .paper import draw_rotor_sets
from .scenario_args import controller_imu_rate, tracker_params
from .simulation import Flight, Outcome, Scenario, sim_of


@dataclass(frozen=True)
class Separation:
    """The closest two vehicles came: ``distance_m`` between ``pair`` at ``at_s`` (simulated)."""

    distance_m: float
    pair: tuple[str, str] | None
    at_s: float

    @property
    def words(self) -> str:
        """``a and b within 0.98 m``."""
        return f"{self.pair[0]} and {self.pair[1]} within {self.distance_m:.2f} m"


class SeparationWatch:
    """The closest two of a fleet's vehicles so far, and the first step they came closer than
    ``min_separation``, one step at a time: the offline fleet's and the fleet simulator node's watch."""

    def __init__(self, names: list[str], min_separation: float):
        self.names, self.min_separation = names, min_separation
        self.closest = Separation(math.inf, None, 0.0)
        self.breach: Separation | None = None

    def update(self, t: float, positions: np.ndarray) -> Separation | None:
        """The vehicles at ``positions`` (V, 3) at ``t`` [s]; the breach, on the step it comes (else None)."""
        distance, i, j = nearest_pair(positions)
        if i < 0:
            return None
        now = Separation(distance, (self.names[i], self.names[j]), t)
        if distance < self.closest.distance_m:
            self.closest = now
        if self.breach is None and distance < self.min_separation:
            self.breach = now
            return now
        return None

    def reason(self, s: Separation) -> str:
        """What a tracker is told to hold for: ``a and b within 0.98 m (min_separation 1 m)``."""
        return f"{s.words} (min_separation {self.min_separation:g} m)"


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
    # Checked as the node checks them, relative to the take-off; then flown in odom, as the fleet's nodes are.
    return {**tracker_params(relative), **mission_overrides(fv)}


def scenario_of(fv: FleetVehicle, duration: float, arm_at: float | None = None,
                land_at: float | None = None) -> tuple[Scenario, str]:
    """The vehicle's flight, and what its plant's rotors are. ``arm_at`` (simulated s): the stack `fly` flies,
    armed at that tick through the pre-arm checks, with the controller's safety logic and the tracker's
    geofence (``simulate --arm-at``); ``land_at``: landed at that tick."""
    vehicle = load_vehicle(fv.vehicle)
    gains_path = fv.gains or gains_file(vehicle.name)
    truth, truth_name = truth_of(fv, vehicle)
    scn = Scenario(vehicle, load_gains(gains_path), fv.controller, truth=truth, sensors=load_sensor_config(),
                   duration=duration, seed=fv.seed, control_rate=controller_imu_rate(gains_path), faults=fv.faults,
                   tracker=mission_params(fv), start_xy=fv.start[:2],
                   initial_euler=(0.0, 0.0, math.radians(fv.start[2])))
    if arm_at is not None:
        fence = {key: scn.tracker.get(key, value) for key, value in FENCE_DEFAULTS.items()}
        scn = scn.with_(arm_at=arm_at, land_at=land_at, fence=fence, steady_from=arm_at + scn.steady_from)
    return scn, truth_name


def sim_runtime(fv: FleetVehicle, sensors, physics_rate: float, command_timeout: float = math.inf) -> SimRuntime:
    """The vehicle's simulated plant and sensors as the fleet's simulator node steps them (its sensor settings
    and physics rate, its command watchdog): the runtime an offline flight of :func:`scenario_of` builds."""
    scn = scenario_of(fv, 1.0)[0].with_(sensors=sensors, physics_rate=physics_rate)
    return sim_of(scn, command_timeout)


def nearest_pair(positions: np.ndarray) -> tuple[float, int, int]:
    """The two closest of the vehicles at ``positions`` (V, 3): their distance [m] and rows (inf, -1, -1 with
    fewer than two)."""
    if len(positions) < 2:
        return math.inf, -1, -1
    gaps = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    gaps[np.tril_indices(len(positions))] = np.inf
    i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    return float(gaps[i, j]), int(i), int(j)


def fly_fleet(fleet: Fleet, duration: float = 40.0, mission: str | None = None, arm_at: float | None = None,
              land_at: float | None = None) -> FleetFlight:
    """Fly every vehicle for ``duration`` s (simulated; with ``arm_at``, from then), side by side; ``mission``
    replaces every vehicle's; ``arm_at``, ``land_at`` as :func:`scenario_of` has them. Missions that would
    cross are a ConfigError, before anything flies."""
    if mission is not None:
        fleet = fleet.with_mission(mission)
    refuse_crossing(fleet)
    end = duration if arm_at is None else arm_at + duration
    built = [scenario_of(fv, end, arm_at, land_at) for fv in fleet.vehicles]
    flights = [Flight(scn, record=True) for scn, _ in built]
    plant = FleetRuntime([f.sim for f in flights])            # one batched plant step for every vehicle
    watch = SeparationWatch(fleet.names, fleet.min_separation)
    while not all(f.done for f in flights):
        for f in flights:
            f.step(integrate=False)
        plant.advance()
        breach = watch.update(plant.t_ns / 1e9, plant.state[:, POS])
        if breach is not None:
            for f in flights:
                f.trk.hold(f"separation: {watch.reason(breach)}")
    return FleetFlight(fleet, [s for s, _ in built], [f.outcome() for f in flights], [n for _, n in built],
                       watch.closest, watch.breach)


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
            "separation_checked": SEPARATION_CHECKED}
