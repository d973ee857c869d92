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

Batch-first, as the rest of the core: one tracker flies N vehicles through
the same mission (each takes off above its own start), from odometry as
nav_msgs/Odometry carries it (body-frame velocity). The per-sample work is two
compiled kernels; the node calls it with N = 1, a Monte Carlo study with many.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from quad_sim.config import Param
from quad_sim.rotation import euler_to_quat_into, quat_to_euler_into, quat_to_matrix_into

from .geofence import FENCE_KEYS, Geofence

MISSIONS = ("hover", "waypoints", "none")     # none: hold where the vehicle armed, for actions and goals

TRACKER_SCHEMA = (
    Param("mission", "str", "hover", "hover at hover_position, fly the waypoints in order, or none: hold where "
          "the vehicle armed (on the ground) until an action or a goal comes", choices=MISSIONS),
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
    points: np.ndarray                      # (N, K, 3): each vehicle's targets in order
    reported: list[bool]                    # False for the implicit take-off point
    arrivals: list[list[Arrival]] = field(default_factory=list)     # per vehicle


def mission_from(params: dict, start: np.ndarray) -> Mission:
    """The targets in order for vehicles starting at ``start`` (N, 3): take-off above each start, then
    the hover point or the waypoints; mission none: the start itself."""
    if params["mission"] == "none":
        return Mission(["start"], np.array(start, float)[:, None, :], [False], [[] for _ in range(len(start))])
    takeoff_z = params["hover_position"][2]
    if params["mission"] == "hover":
        names, pts = ["hover"], np.array([params["hover_position"]], float)
    else:
        names = list(params["waypoints.names"])
        pts = np.column_stack([params[f"waypoints.{a}"] for a in "xyz"]).astype(float)
        takeoff_z = pts[0][2]
    n = len(start)
    takeoff = np.column_stack([start[:, 0], start[:, 1], np.full(n, takeoff_z)])
    points = np.concatenate([takeoff[:, None, :], np.broadcast_to(pts, (n, *pts.shape))], axis=1)
    return Mission(["takeoff", *names], points, [False] + [True] * len(names), [[] for _ in range(n)])


def check_waypoints(params: dict) -> None:
    """The mission's targets are complete and each may be flown to (altitude limits, geofence)."""
    n = len(params["waypoints.names"])
    lengths = {a: len(params[f"waypoints.{a}"]) for a in "xyz"}
    if n == 0 or any(v != n for v in lengths.values()):
        raise ValueError(f"parameter 'waypoints': names, x, y and z must have the same length > 0, got "
                         f"{n} names and x/y/z lengths {lengths['x']}/{lengths['y']}/{lengths['z']}")
    if params["mission"] == "none":
        return
    fence = Geofence({k: params[k] for k in FENCE_KEYS if k in params})
    targets = ([("hover_position", params["hover_position"])] if params["mission"] == "hover" else
               [(f"waypoint {name}", [params[f"waypoints.{a}"][i] for a in "xyz"])
                for i, name in enumerate(params["waypoints.names"])])
    for name, point in targets:
        refusal = fence.goal_refusal(point)
        if refusal:
            raise ValueError(f"parameter '{'hover_position' if name == 'hover_position' else 'waypoints'}': "
                             f"{name} at {list(point)}: {refusal}")


@njit(cache=True)
def _hold(t, position, target, radius, hold_time, hold_start, hold_max, hold_sum, hold_n, recorded, complete):
    """Hold bookkeeping against the current targets; True if a vehicle completed its hold just now."""
    any_complete = False
    for n in range(position.shape[0]):
        d = math.sqrt((position[n, 0] - target[n, 0]) ** 2 + (position[n, 1] - target[n, 1]) ** 2
                      + (position[n, 2] - target[n, 2]) ** 2)
        complete[n] = False
        if d > radius:
            hold_start[n] = np.nan
            continue
        if np.isnan(hold_start[n]):
            hold_start[n], hold_max[n], hold_sum[n], hold_n[n] = t, d, 0.0, 0
        hold_max[n] = max(hold_max[n], d)
        hold_sum[n] += d
        hold_n[n] += 1
        if not recorded[n] and t - hold_start[n] + 1e-9 >= hold_time:
            complete[n] = True
            any_complete = True
    return any_complete


@njit(cache=True)
def _bounded(x: float) -> float:
    """``x`` within +-1e100 (``x`` is never NaN here: a difference of finite values or infinities of one sign)."""
    return min(max(x, -1e100), 1e100)


@njit(cache=True)
def _reference(dt, target, position, orientation, velocity_body, gains, carrot, carrot_velocity, setpoint,
               setpoint_orientation, rotation, euler):
    """Move each carrot towards its target, PD on it -> (roll, pitch, yaw, z) setpoints and their quaternion.

    ``gains`` = speed limit, accel limit, kp, kd, tilt limit [rad], yaw setpoint [rad], gravity; ``rotation``
    (N, 3, 3) and ``euler`` (N, 3): work space.
    """
    speed_limit, accel_limit, kp, kd, limit, yaw_setpoint, gravity = (gains[0], gains[1], gains[2], gains[3],
                                                                      gains[4], gains[5], gains[6])
    n_vehicles = position.shape[0]
    quat_to_matrix_into(orientation, rotation)
    quat_to_euler_into(orientation, euler)
    for n in range(n_vehicles):
        dist = math.sqrt((target[n, 0] - carrot[n, 0]) ** 2 + (target[n, 1] - carrot[n, 1]) ** 2
                         + (target[n, 2] - carrot[n, 2]) ** 2)
        # Slow down before the target (v^2 = 2 a d), so the vehicle does not overshoot it.
        speed = min(speed_limit, math.sqrt(2.0 * accel_limit * dist))
        step = min(dist, speed * dt)
        for j in range(3):
            move = (target[n, j] - carrot[n, j]) / dist * step if dist > 1e-12 else 0.0
            carrot[n, j] += move
            carrot_velocity[n, j] = move / dt if dt > 0 else 0.0
        r, vb = rotation[n], velocity_body[n]           # body (child frame) velocity to odom
        vx = r[0, 0] * vb[0] + r[0, 1] * vb[1] + r[0, 2] * vb[2]
        vy = r[1, 0] * vb[0] + r[1, 1] * vb[1] + r[1, 2] * vb[2]
        # Errors bounded far beyond any flight, so that odometry of huge finite values cannot overflow into
        # inf - inf or inf * 0 (NaN setpoints); within the bound they are exact.
        ax = kp * _bounded(carrot[n, 0] - position[n, 0]) + kd * _bounded(carrot_velocity[n, 0] - vx)
        ay = kp * _bounded(carrot[n, 1] - position[n, 1]) + kd * _bounded(carrot_velocity[n, 1] - vy)
        # Small-angle inversion about the current yaw.
        cy, sy = math.cos(euler[n, 2]), math.sin(euler[n, 2])
        setpoint[n, 0] = min(max((ax * sy - ay * cy) / gravity, -limit), limit)
        setpoint[n, 1] = min(max((ax * cy + ay * sy) / gravity, -limit), limit)
        setpoint[n, 2] = yaw_setpoint
        setpoint[n, 3] = carrot[n, 2]
    euler_to_quat_into(setpoint[:, :3], setpoint_orientation)


#: What :func:`_tracked` did with a sample: refused it (not finite, not a unit quaternion), flew it, or stopped
#: after the hold's bookkeeping because a vehicle completed its hold (the caller moves on, then flies it).
REFUSED, FLOWN, HOLD_COMPLETE = 0, 1, 2


@njit(cache=True)
def _tracked(t, dt, position, orientation, velocity, q_unit, last_position, op_position, fence, points, index, hold,
             holds, hold_n, recorded, complete, target, gains, carrot, carrot_velocity, setpoint, setpoint_orientation,
             rotation, euler, reference_position, reference_orientation):
    """One odometry sample of a running mission in one call: what :meth:`.TrackerRuntime.odometry` does stage by
    stage with the same kernels in the same order (the unit check into ``q_unit``, ``last_position`` and
    vehicle 0's ``op_position`` (3,) kept, the hold against the targets ``points[n, index[n]]``, the
    reference into ``setpoint`` and the reference point and attitude). ``hold`` = (acceptance radius, hold
    time); ``holds`` (3, N) the holds' start, largest and summed distance; ``fence`` = (radius, ceiling [m],
    enabled). Returns (REFUSED, FLOWN or HOLD_COMPLETE, whether a vehicle may be outside the fence: then its
    words come from :meth:`.Geofence.breaches`; clearly inside by a margin, they are "")."""
    if not _unit(position, orientation, velocity, q_unit):
        return REFUSED, False
    n_vehicles = position.shape[0]
    for n in range(n_vehicles):
        for j in range(3):
            last_position[n, j] = position[n, j]
            target[n, j] = points[n, index[n], j]
    for j in range(3):
        op_position[j] = position[0, j]
    outside = False
    if fence[2] != 0.0:
        inner = fence[0] * (1.0 - 1e-9)
        for n in range(n_vehicles):
            if not (position[n, 0] ** 2 + position[n, 1] ** 2 < inner * inner and position[n, 2] <= fence[1]):
                outside = True
    if _hold(t, position, target, hold[0], hold[1], holds[0], holds[1], holds[2], hold_n, recorded, complete):
        return HOLD_COMPLETE, outside
    _reference(dt, target, position, q_unit, velocity, gains, carrot, carrot_velocity, setpoint,
               setpoint_orientation, rotation, euler)
    for n in range(n_vehicles):
        for j in range(3):
            reference_position[n, j] = carrot[n, j]
        for j in range(4):
            reference_orientation[n, j] = setpoint_orientation[n, j]
    return FLOWN, outside


@njit(cache=True)
def _unit(position, orientation, velocity, q_unit) -> bool:
    """Every value finite and every quaternion a unit one (within 1 %): then ``q_unit`` holds them normalised."""
    for n in range(position.shape[0]):
        norm = math.sqrt(orientation[n, 0] ** 2 + orientation[n, 1] ** 2 + orientation[n, 2] ** 2
                         + orientation[n, 3] ** 2)
        if not abs(norm - 1.0) <= 0.01:
            return False
        for j in range(3):
            if not (math.isfinite(position[n, j]) and math.isfinite(velocity[n, j])):
                return False
        for j in range(4):
            q_unit[n, j] = orientation[n, j] / norm
    return True


class PositionTracker:
    """The outer loop of N vehicles: ``update(t, position, orientation, velocity) -> (N, 4)`` roll, pitch,
    yaw, z setpoints; ``setpoint_orientation`` (N, 4) holds the attitude as a quaternion."""

    def __init__(self, params: dict, start: np.ndarray, gravity: float = 9.81, check: bool = True):
        """``check`` False: fly the targets unchecked (a failsafe's way back into the geofence)."""
        if check:
            check_waypoints(params)
        start = np.atleast_2d(np.asarray(start, float))
        n = len(start)
        self.gravity = gravity
        self.p = params
        self.mission = mission_from(params, start)
        self.index = np.zeros(n, dtype=np.int64)
        self.carrot = start.copy()
        self.carrot_velocity = np.zeros((n, 3))
        self.setpoint_orientation = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.holds = np.zeros((3, n))                 # rows: the views below (one array for the fused kernel)
        self.hold_start, self.hold_max, self.hold_sum = self.holds
        self.hold_start[:] = np.nan                   # nan: not within the radius
        self.hold_n = np.zeros(n, dtype=np.int64)
        self.recorded = np.zeros(n, dtype=np.bool_)   # the current target's hold is complete (the last one)
        self._complete = np.zeros(n, dtype=np.bool_)
        self._rows = np.arange(n)
        self._last_t: float | None = None
        self._target, self._rotation, self._euler = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3))

    @property
    def p(self) -> dict:
        return self._p

    @p.setter
    def p(self, params: dict) -> None:
        self._p = params
        self._gains = np.array([params["speed_limit"], params["accel_limit"], params["kp"], params["kd"],
                                math.radians(params["max_tilt_setpoint_deg"]), math.radians(params["yaw_deg"]),
                                self.gravity])

    @property
    def target(self) -> np.ndarray:
        return self.mission.points[self._rows, self.index]

    @property
    def done(self) -> np.ndarray:
        last = len(self.mission.names) - 1
        return (self.index == last) & (self.recorded | (not self.mission.reported[last]))

    def finished(self, n: int) -> bool:
        """``done`` of vehicle ``n`` alone (a sample's check, without the arrays)."""
        last = len(self.mission.names) - 1
        return bool(self.index[n] == last and (self.recorded[n] or not self.mission.reported[last]))

    def set_goal(self, position, yaw_deg: float | None = None) -> None:
        """A new goal at run time for every vehicle: hover there (the mission so far is kept in ``arrivals``)."""
        self.fly_to(np.asarray(position, float)[None, :], ["goal"], yaw_deg)

    def fly_to(self, points, names: list[str], yaw_deg: float | None = None, speed: float | None = None) -> int:
        """Fly every vehicle through ``points`` (K, 3), or each through its own (N, K, 3), now, named ``names``,
        holding at the last; the mission so far stays in ``arrivals``. ``yaw_deg``, ``speed``: this yaw setpoint
        and carrot speed [deg, m/s] from now on (None: as they are). The index of the first new target."""
        n, first = len(self.index), len(self.mission.names)
        points = np.asarray(points, float)
        self.mission.names.extend(names)
        self.mission.points = np.concatenate([self.mission.points, np.broadcast_to(points, (n, len(names), 3))],
                                             axis=1)
        self.mission.reported.extend([True] * len(names))
        self.index[:] = first
        self.hold_start[:] = np.nan
        self.recorded[:] = False
        if yaw_deg is not None or speed is not None:
            self.p = {**self.p, **({} if yaw_deg is None else {"yaw_deg": yaw_deg}),
                      **({} if speed is None else {"speed_limit": speed})}
        return first

    def update(self, t: float, position: np.ndarray, orientation: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Odometry of every vehicle at time ``t``: position (N, 3) and orientation (N, 4, unit, w first) in
        odom, linear velocity (N, 3) in the body frame. Returns the setpoints (N, 4)."""
        dt, self._last_t = self.dt(t), t
        position, target = np.ascontiguousarray(position, dtype=float), self.target
        if _hold(t, position, target, self.p["acceptance_radius"], self.p["hold_time"], self.hold_start,
                 self.hold_max, self.hold_sum, self.hold_n, self.recorded, self._complete):
            self._advance(np.flatnonzero(self._complete))
        setpoint = np.empty((len(position), 4))
        self.reference(dt, position, orientation, velocity, setpoint)
        return setpoint

    def track_into(self, t: float, position: np.ndarray, orientation: np.ndarray, velocity: np.ndarray,
                   q_unit: np.ndarray, last_position: np.ndarray, op_position: np.ndarray, fence: np.ndarray,
                   setpoint: np.ndarray, reference_position: np.ndarray, reference_orientation: np.ndarray):
        """A running mission's odometry sample for :meth:`.TrackerRuntime.odometry`, in one compiled call
        (:func:`_tracked`, its arguments of these names) unless a vehicle completes its hold: then the move
        to the next target and the reference stage follow it, as in :meth:`update`. Returns what
        :func:`_tracked` does; a refused sample leaves the tracker as it was."""
        dt, p = self.dt(t), self.p
        code, outside = _tracked(t, dt, position, orientation, velocity, q_unit, last_position, op_position, fence,
                                 self.mission.points, self.index, (p["acceptance_radius"], p["hold_time"]),
                                 self.holds, self.hold_n, self.recorded, self._complete, self._target, self._gains,
                                 self.carrot, self.carrot_velocity, setpoint, self.setpoint_orientation,
                                 self._rotation, self._euler, reference_position, reference_orientation)
        if code != REFUSED:
            self._last_t = t
        if code == HOLD_COMPLETE:
            self._advance(np.flatnonzero(self._complete))
            self.reference(dt, position, q_unit, velocity, setpoint)
            reference_position[:] = self.carrot
            reference_orientation[:] = self.setpoint_orientation
        return code, outside

    def dt(self, t: float) -> float:
        """The time from the last sample taken to ``t`` [s] (0 before the first)."""
        return 0.0 if self._last_t is None else max(t - self._last_t, 0.0)

    def reference(self, dt: float, position, orientation, velocity, setpoint: np.ndarray) -> None:
        """The reference stage of :meth:`update` after its hold, towards the current targets, into ``setpoint``
        (N, 4)."""
        _reference(dt, self.target, np.ascontiguousarray(position, dtype=float),
                   np.ascontiguousarray(orientation, dtype=float), np.ascontiguousarray(velocity, dtype=float),
                   self._gains, self.carrot, self.carrot_velocity, setpoint, self.setpoint_orientation,
                   self._rotation, self._euler)

    def _advance(self, vehicles: np.ndarray) -> None:
        """Vehicles whose hold just completed: report the arrival, move on (the last target is kept)."""
        m, last = self.mission, len(self.mission.names) - 1
        for n in vehicles:
            i = self.index[n]
            if m.reported[i]:
                m.arrivals[n].append(Arrival(m.names[i], float(self.hold_start[n]),
                                             float(self.hold_sum[n] / self.hold_n[n]), float(self.hold_max[n])))
            if i < last:
                self.index[n] += 1
                self.hold_start[n] = np.nan
            else:
                self.recorded[n] = True


def return_tracker(params: dict, fence: Geofence, position, gravity: float) -> PositionTracker:
    """The tracker of a failsafe: from ``position`` (3,) to a hover where the vehicle is, or, outside the
    geofence, ``fence.return_margin`` inside it (unchecked: it may start below ``min_altitude``)."""
    point = fence.return_point(position)
    return PositionTracker({**params, "mission": "hover", "hover_position": point.tolist()},
                           np.array([position], dtype=float), gravity, check=False)
