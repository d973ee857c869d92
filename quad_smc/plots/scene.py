"""What the `visualizer` node draws, ROS-free: the vehicle at its pose, its rotors coloured by their share
of the commanded thrust, the setpoint, the path flown and the waypoints, as plain marker descriptions.

The node turns each :class:`Shape` into a visualization_msgs/Marker in the odometry's frame; RViz and
Foxglove draw them with the vehicle's frames from /tf (docs/visualization.md).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from quad_sim.rotation import quat_to_matrix
from quad_sim.vehicle import Vehicle

IDLE_GREY = (0.55, 0.55, 0.55, 1.0)


@dataclass
class Shape:
    """One marker: ``kind`` as visualization_msgs/Marker names it (CUBE, CYLINDER, SPHERE, LINE_LIST,
    LINE_STRIP, SPHERE_LIST, TEXT_VIEW_FACING); pose in the world frame; ``points`` in the shape's frame."""
    ns: str
    id: int
    kind: str
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (1.0, 0.0, 0.0, 0.0)                  # w, x, y, z
    scale: tuple = (1.0, 1.0, 1.0)
    color: tuple = (1.0, 1.0, 1.0, 1.0)                        # r, g, b, a in 0..1
    points: list = field(default_factory=list)
    text: str = ""


def thrust_shares(speeds, k) -> np.ndarray | None:
    """Each rotor's share of the commanded thrust, k_i w_i^2 / sum (None when nothing is commanded)."""
    thrust = np.asarray(k, dtype=float) * np.square(np.asarray(speeds, dtype=float))
    total = float(thrust.sum())
    return thrust / total if total > 0 else None


def rotor_colours(speeds, k) -> list[tuple]:
    """A rotor's colour from its share of the thrust: orange whose brightness grows with the share, full at
    half of all the thrust (a quarter, hover on identical rotors, is half bright); grey when none is
    commanded. A rotor commanded faster than another (same k) is drawn brighter."""
    shares = thrust_shares(speeds, k)
    if shares is None:
        return [IDLE_GREY] * len(np.atleast_1d(speeds))
    out = []
    for s in shares:
        b = float(np.clip(2.0 * s, 0.0, 1.0))
        out.append((b, 0.55 * b, 0.1 * b, 1.0))
    return out


class Scene:
    """The latest odometry pose, command and setpoint, the path behind, and the waypoints, as shapes."""

    def __init__(self, vehicle: Vehicle, waypoints: dict[str, tuple] | None = None, path_points: int = 2000,
                 path_spacing: float = 0.01):
        self.vehicle, self.waypoints = vehicle, dict(waypoints or {})
        self.path: deque = deque(maxlen=path_points)
        self.path_spacing = path_spacing
        self.position = self.orientation = None
        self.speeds = np.zeros(len(vehicle.positions))
        self.setpoint = None

    def odometry(self, position, orientation) -> None:
        """A pose of base_link in the world frame: position (x, y, z), orientation (w, x, y, z)."""
        self.position, self.orientation = tuple(map(float, position)), tuple(map(float, orientation))
        if not self.path or np.linalg.norm(np.subtract(self.position, self.path[-1])) >= self.path_spacing:
            self.path.append(self.position)

    def command(self, speeds) -> None:
        self.speeds = np.asarray(speeds, dtype=float)

    def setpoint_at(self, position) -> None:
        self.setpoint = tuple(map(float, position))

    def shapes(self) -> list[Shape]:
        out = [self._waypoint(i, name, p) for i, (name, p) in enumerate(self.waypoints.items())]
        if self.waypoints:
            out.append(Shape("waypoints", 0, "SPHERE_LIST", scale=(0.08, 0.08, 0.08), color=(0.2, 0.5, 1.0, 0.9),
                             points=[tuple(p) for p in self.waypoints.values()]))
        if self.setpoint is not None:
            out.append(Shape("setpoint", 0, "SPHERE", self.setpoint, scale=(0.06, 0.06, 0.06),
                             color=(0.1, 0.9, 0.3, 0.9)))
        if len(self.path) > 1:
            out.append(Shape("path", 0, "LINE_STRIP", scale=(0.01, 0.0, 0.0), color=(0.9, 0.9, 0.2, 0.8),
                             points=list(self.path)))
        if self.position is not None:
            out += self._vehicle()
        return out

    def _waypoint(self, i: int, name: str, p) -> Shape:
        return Shape("waypoint_names", i, "TEXT_VIEW_FACING", (p[0], p[1], p[2] + 0.15), scale=(0.0, 0.0, 0.12),
                     color=(0.2, 0.5, 1.0, 1.0), text=name)

    def _vehicle(self) -> list[Shape]:
        v, arm = self.vehicle, self.vehicle.arm_length
        pose = dict(position=self.position, orientation=self.orientation)
        rot = quat_to_matrix(np.array([self.orientation]))[0]
        hubs = [tuple(np.add(self.position, rot @ r)) for r in v.positions]
        shapes = [Shape("body", 0, "CUBE", **pose, scale=(0.35 * arm, 0.35 * arm, 0.12 * arm),
                        color=(0.3, 0.3, 0.35, 1.0)),
                  Shape("arms", 0, "LINE_LIST", **pose, scale=(0.06 * arm, 0.0, 0.0), color=(0.2, 0.2, 0.2, 1.0),
                        points=[q for r in v.positions for q in ((0.0, 0.0, 0.0), tuple(map(float, r)))])]
        for i, (hub, colour) in enumerate(zip(hubs, rotor_colours(self.speeds, v.nominal.k))):
            shapes.append(Shape("rotors", i, "CYLINDER", tuple(map(float, hub)), self.orientation,
                                scale=(0.9 * arm, 0.9 * arm, 0.02 * arm), color=colour))
        return shapes
