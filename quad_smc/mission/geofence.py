"""Where the vehicle may be sent and may be: goal checks, altitude limits and a geofence.

One implementation for the tracker (goals, waypoints, and the verdict on the odometry that starts
the controller's failsafe) and the offline simulation, so a study can include a fence breach and fly it as the
nodes do. The fence is a vertical cylinder of ``fence.radius`` about the odom frame's origin,
which REP-105 puts where the vehicle started (the take-off point), up to ``fence.max_altitude``.
Goals must also lie within ``min_altitude`` .. ``max_altitude``: a goal near the ground is no way
to land (the ``land`` service's job), and above the sonar's range the altitude is not known.
"""
from __future__ import annotations

import math

import numpy as np

from quad_sim.config import ConfigError, Param

FENCE_SCHEMA = (
    Param("min_altitude", "float", 0.3, "goals and waypoints below this are refused [m]", low=0.0, high=1e4),
    Param("max_altitude", "float", 3.5, "goals and waypoints above this are refused (the sonar reaches 4 m) [m]",
          low=0.0, high=1e4, low_open=True),
    Param("fence.enabled", "bool", True, "check goals and waypoints against the fence, and fail safe on leaving it"),
    Param("fence.radius", "float", 10.0, "fence: horizontal distance from the odom origin (the take-off point) "
          "[m]", low=0.0, high=1e5, low_open=True),
    Param("fence.max_altitude", "float", 4.0, "fence ceiling [m]", low=0.0, high=1e4, low_open=True),
    Param("fence.return_margin", "float", 0.5, "after a breach, the vehicle is sent this far inside the fence "
          "before it lands [m]", low=0.0, high=1e4),
)
FENCE_KEYS = tuple(p.name for p in FENCE_SCHEMA)
FENCE_DEFAULTS = {p.name: p.default for p in FENCE_SCHEMA}


def check_limits(params: dict) -> None:
    """The limits are consistent: raise ConfigError naming the values that are not."""
    if params["min_altitude"] >= params["max_altitude"]:
        raise ConfigError(f"parameter 'min_altitude' ({params['min_altitude']:g} m) must be below max_altitude "
                          f"({params['max_altitude']:g} m)")
    if params["fence.enabled"] and params["max_altitude"] > params["fence.max_altitude"]:
        raise ConfigError(f"parameter 'max_altitude' ({params['max_altitude']:g} m) must not exceed "
                          f"fence.max_altitude ({params['fence.max_altitude']:g} m): a goal would be outside the fence")
    if params["fence.enabled"] and params["fence.return_margin"] >= params["fence.radius"]:
        raise ConfigError(f"parameter 'fence.return_margin' ({params['fence.return_margin']:g} m) must be below "
                          f"fence.radius ({params['fence.radius']:g} m)")


class Geofence:
    """The limits of one flight; positions are (N, 3) in odom, or (3,)."""

    def __init__(self, params: dict | None = None):
        params = {**FENCE_DEFAULTS, **(params or {})}
        check_limits(params)
        self.p = {k: params[k] for k in FENCE_KEYS}
        #: (radius, ceiling [m], enabled) for a compiled check (mission.tracker._tracked)
        self.limits = np.array([self.p["fence.radius"], self.p["fence.max_altitude"], float(self.p["fence.enabled"])])

    def breach(self, position) -> str:
        """Why ``position`` (3,) is outside the fence, or "" (also when the fence is off)."""
        outside = self._outside(position)
        return f"geofence: {outside}" if outside else ""

    def breaches(self, positions) -> list[str]:
        """:meth:`breach` of each row of ``positions`` (N, 3); the words are built only for a row outside."""
        if not self.p["fence.enabled"]:
            return [""] * len(positions)
        radius, top = self.p["fence.radius"], self.p["fence.max_altitude"]
        return ["" if math.hypot(x, y) <= radius and z <= top else self.breach((x, y, z))
                for x, y, z in np.asarray(positions, dtype=float).tolist()]

    def _outside(self, position) -> str:
        if not self.p["fence.enabled"]:
            return ""
        x, y, z = np.asarray(position, dtype=float).tolist()
        r = math.hypot(x, y)
        if r > self.p["fence.radius"]:
            return f"{r:.2f} m from the take-off point, beyond fence.radius {self.p['fence.radius']:g} m"
        if z > self.p["fence.max_altitude"]:
            return f"altitude {z:.2f} m above fence.max_altitude {self.p['fence.max_altitude']:g} m"
        return ""

    def return_point(self, position) -> np.ndarray:
        """Where to hold before landing: ``position`` itself when well inside, else the point
        ``fence.return_margin`` inside the fence towards the take-off point (and below its ceiling)."""
        point = np.array(position, dtype=float)
        if not self.p["fence.enabled"]:
            return point
        limit = self.p["fence.radius"] - self.p["fence.return_margin"]
        r = math.hypot(point[0], point[1])
        if r > limit:
            point[:2] *= limit / r
        point[2] = min(point[2], self.p["fence.max_altitude"] - self.p["fence.return_margin"])
        return point

    def goal_refusal(self, position, orientation=None, frame: str | None = None, expected_frame: str = "odom") -> str:
        """Why a goal (or a waypoint) is refused, or "" when it may be flown to.

        ``orientation`` (w, x, y, z) must be a unit quaternion when given; ``frame`` must be the
        tracker's odometry frame: without tf no other frame can be turned into it.
        """
        if frame is not None and frame != expected_frame:
            return (f"frame_id '{frame}' is not the odometry frame '{expected_frame}' (no transform between them "
                    "here)")
        values = [float(v) for v in position] + ([float(v) for v in orientation] if orientation is not None else [])
        if not all(map(math.isfinite, values)):
            return f"not finite: position {[float(v) for v in position]}"
        if orientation is not None and abs(math.sqrt(sum(v * v for v in values[3:])) - 1.0) > 0.01:
            return f"orientation {values[3:]} is not a unit quaternion"
        z = values[2]
        if z < self.p["min_altitude"]:
            return f"altitude {z:.2f} m below min_altitude {self.p['min_altitude']:g} m (a goal is no way to land)"
        if z > self.p["max_altitude"]:
            return f"altitude {z:.2f} m above max_altitude {self.p['max_altitude']:g} m"
        outside = self._outside(values[:3])
        return f"outside the geofence: {outside}" if outside else ""
