"""Position tracker: hover at a point, or fly a path through named waypoints.

The outer loop of the stack. A reference point (the "carrot") moves towards
the active target at ``speed_limit``, slowing down before it at ``accel_limit``; a PD law on the carrot gives the
horizontal acceleration wanted, which becomes roll and pitch setpoints for
the attitude controller (small-angle inversion about the current yaw, tilt
limited); the carrot's height is the altitude setpoint.

A waypoint counts as reached when the vehicle has stayed within
``acceptance_radius`` of it for ``hold_time``; the tracker then moves on. Its
arrival time (when it entered the radius for that hold) and the mean and
largest distance during the hold are reported.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quad_sim.config import Param

TRACKER_SCHEMA = (
    Param("mission", "str", "hover", "hover at hover_position, or fly the waypoints in order",
          choices=("hover", "waypoints")),
    Param("hover_position", "float[]", [0.0, 0.0, 1.0], "hover point x, y, z in odom [m]", low=-1e4, high=1e4,
          length=3),
    Param("waypoints.names", "str[]", ["A", "B", "C", "D"], "waypoint names, in flight order"),
    Param("waypoints.x", "float[]", [1.5, 1.5, 0.0, 0.0], "waypoint x in odom [m]", low=-1e4, high=1e4),
    Param("waypoints.y", "float[]", [0.0, 1.5, 1.5, 0.0], "waypoint y in odom [m]", low=-1e4, high=1e4),
    Param("waypoints.z", "float[]", [1.0, 1.0, 1.0, 1.0], "waypoint z in odom [m]", low=0.0, high=1e4),
    Param("acceptance_radius", "float", 0.15, "a waypoint is reached within this distance [m]", low=0.01,
          high=100.0),
    Param("hold_time", "float", 2.0, "time to stay within the radius before moving on [s]", low=0.0, high=600.0),
    Param("speed_limit", "float", 0.5, "speed of the reference point along the path [m/s]", low=0.01, high=20.0),
    Param("accel_limit", "float", 0.15, "the reference point slows down at this rate before a target [m/s^2]",
          low=0.01, high=50.0),
    Param("kp", "float", 1.5, "position gain [1/s^2]", low=0.0, high=100.0),
    Param("kd", "float", 2.2, "velocity gain [1/s]", low=0.0, high=100.0),
    Param("max_tilt_setpoint_deg", "float", 15.0, "largest roll/pitch setpoint [deg]", low=0.1, high=45.0),
    Param("yaw_deg", "float", 0.0, "yaw setpoint [deg] (the paper: 0 deg)", low=-180.0, high=180.0),
)


@dataclass
class Arrival:
    name: str
    arrival_s: float
    error_m: float          # mean distance from the waypoint during the hold
    max_error_m: float      # largest distance during the hold (at most acceptance_radius)


@dataclass
class Mission:
    names: list[str]
    points: np.ndarray              # (K, 3)
    reported: list[bool]            # False for the implicit take-off point
    arrivals: list[Arrival] = field(default_factory=list)


def mission_from(params: dict, start: np.ndarray) -> Mission:
    """The targets in order: take-off above ``start``, then the hover point or the waypoints."""
    takeoff_z = params["hover_position"][2]
    if params["mission"] == "hover":
        names, pts = ["hover"], [params["hover_position"]]
    else:
        names = list(params["waypoints.names"])
        pts = np.column_stack([params[f"waypoints.{a}"] for a in "xyz"])
        takeoff_z = pts[0][2]
    takeoff = [start[0], start[1], takeoff_z]
    return Mission(["takeoff", *names], np.vstack([takeoff, *pts]), [False] + [True] * len(names))


def check_waypoints(params: dict) -> None:
    n = len(params["waypoints.names"])
    lengths = {a: len(params[f"waypoints.{a}"]) for a in "xyz"}
    if n == 0 or any(v != n for v in lengths.values()):
        raise ValueError(f"parameter 'waypoints': names, x, y and z must have the same length > 0, got "
                         f"{n} names and x/y/z lengths {lengths['x']}/{lengths['y']}/{lengths['z']}")


class PositionTracker:
    """One vehicle's outer loop: ``update(t, position, velocity, yaw) -> (roll, pitch, yaw, z)``."""

    def __init__(self, params: dict, start: np.ndarray, gravity: float = 9.81):
        check_waypoints(params)
        self.p, self.gravity = params, gravity
        self.mission = mission_from(params, np.asarray(start, float))
        self.index = 0
        self.carrot = np.asarray(start, float).copy()
        self.carrot_velocity = np.zeros(3)
        self.hold_start: float | None = None
        self.hold_error = 0.0
        self._last_t: float | None = None

    @property
    def target(self) -> np.ndarray:
        return self.mission.points[self.index]

    @property
    def done(self) -> bool:
        return self.index == len(self.mission.points) - 1 and (
            not self.mission.reported[self.index] or len(self.mission.arrivals) == sum(self.mission.reported))

    def set_goal(self, position, yaw_deg: float | None = None) -> None:
        """A new goal at run time: hover there (the mission so far is kept in ``arrivals``)."""
        self.mission.names.append("goal")
        self.mission.points = np.vstack([self.mission.points, np.asarray(position, float)])
        self.mission.reported.append(True)
        self.index = len(self.mission.points) - 1
        self.hold_start = None
        if yaw_deg is not None:
            self.p = {**self.p, "yaw_deg": yaw_deg}

    def _advance(self, t: float, position: np.ndarray) -> None:
        distance = float(np.linalg.norm(position - self.target))
        if distance > self.p["acceptance_radius"]:
            self.hold_start = None
            return
        if self.hold_start is None:
            self.hold_start, self.hold_error, self.hold_sum, self.hold_n = t, distance, 0.0, 0
        self.hold_error = max(self.hold_error, distance)
        self.hold_sum, self.hold_n = self.hold_sum + distance, self.hold_n + 1
        if t - self.hold_start + 1e-9 >= self.p["hold_time"]:
            if self.mission.reported[self.index] and not self._arrived(self.index):
                self.mission.arrivals.append(Arrival(self.mission.names[self.index], self.hold_start,
                                                     self.hold_sum / self.hold_n, self.hold_error))
            if self.index < len(self.mission.points) - 1:
                self.index += 1
                self.hold_start = None

    def _arrived(self, index: int) -> bool:
        return sum(self.mission.reported[:index + 1]) <= len(self.mission.arrivals)

    def update(self, t: float, position: np.ndarray, velocity: np.ndarray, yaw: float) -> np.ndarray:
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        self._advance(t, position)
        # Move the carrot towards the target at the speed limit.
        gap = self.target - self.carrot
        dist = float(np.linalg.norm(gap))
        # Slow down before the target (v^2 = 2 a d), so the vehicle does not overshoot it.
        speed = min(self.p["speed_limit"], float(np.sqrt(2.0 * self.p["accel_limit"] * dist)))
        step = min(dist, speed * dt)
        move = gap / dist * step if dist > 1e-12 else np.zeros(3)
        self.carrot = self.carrot + move
        self.carrot_velocity = move / dt if dt > 0 else np.zeros(3)
        acc = self.p["kp"] * (self.carrot[:2] - position[:2]) + self.p["kd"] * (self.carrot_velocity[:2] - velocity[:2])
        cy, sy = np.cos(yaw), np.sin(yaw)
        limit = np.radians(self.p["max_tilt_setpoint_deg"])
        pitch = np.clip((acc[0] * cy + acc[1] * sy) / self.gravity, -limit, limit)
        roll = np.clip((acc[0] * sy - acc[1] * cy) / self.gravity, -limit, limit)
        return np.array([roll, pitch, np.radians(self.p["yaw_deg"]), self.carrot[2]])
