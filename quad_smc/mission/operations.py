"""What an action asks of the tracker, with no ROS in it: take off, go to, follow a path, land.

An :class:`Operation` is one request the tracker flies: its targets (named, in
the tracker's mission from ``first`` on), its status and, when it ended, why.
:class:`~quad_smc.mission.runtime.TrackerRuntime` runs one at a time: a new one
preempts the running one (whose message says so), a cancel holds the vehicle
where it is, a refused one never starts (its message says why). The
``mission`` parameter and the ``goal`` topic are operations too (kinds
``mission`` and ``goal``), begun at arming and on each goal; the node's action
servers (``position_tracker``) only turn goals and results into messages.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .tracker import PositionTracker

RUNNING, SUCCEEDED, ABORTED, CANCELED = "running", "succeeded", "aborted", "canceled"
LAND_HANDOVER_M = 0.05   # a land's own descent hands over to the controller's this far above the ground [m]
ARM_WAIT_S = 10.0        # a takeoff that comes before the arming waits this long for it [s, simulated]


@dataclass
class Operation:
    kind: str                   # mission, goal, takeoff, goto, follow_path, land
    ids: list[str]              # its targets' names, in order
    first: int = 0              # its first target's index in the tracker's mission
    arrivals_from: int = 0      # vehicle 0's arrivals before it began
    status: str = RUNNING       # running, succeeded, aborted, canceled
    message: str = ""           # why it ended, when it did not succeed
    descent_speed: float = 0.0  # land: the tracker's descent [m/s] (0: the controller's own, at once)
    handed_over: bool = False   # land: the controller was asked to land
    touchdown_altitude: float = math.nan     # land: the altitude at touchdown [m]
    reached: list[str] = field(default_factory=list)   # ids reached, in order
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))   # vehicle 0's, newest [m]
    distance_left: float = math.nan          # [m] along the rest of its targets
    current_id: str = ""
    waits: tuple | None = None               # a takeoff before the arming: (height, climb speed, until [s];
                                             # None: ARM_WAIT_S from the first odometry sample)

    @property
    def running(self) -> bool:
        return self.status == RUNNING

    def end(self, status: str, message: str = "") -> bool:
        """End it (once; True when this call did) with ``status`` and why."""
        if not self.running:
            return False
        self.status, self.message = status, message
        return True


def refused(kind: str, why: str) -> Operation:
    """An operation that never starts: aborted, its message the reason."""
    return Operation(kind, [], status=ABORTED, message=f"refused: {why}")


def path_left(position, targets) -> float:
    """From ``position`` (3,) through ``targets`` (K, 3) in order: the length [m]."""
    points = np.vstack([np.asarray(position, float)[None, :], np.asarray(targets, float).reshape(-1, 3)])
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def face(position, goal) -> float | None:
    """The yaw [deg] that faces ``goal`` from ``position`` (horizontally; None when above it)."""
    dx, dy = goal[0] - position[0], goal[1] - position[1]
    return math.degrees(math.atan2(dy, dx)) if math.hypot(dx, dy) > 1e-6 else None


class Operations:
    """The operations of :class:`~quad_smc.mission.runtime.TrackerRuntime`, which it inherits: what the actions
    ask. They read the runtime's state (``tracker``, ``fence``, ``modes``, ``returns``, ``last_position``,
    ``last_t``, ``ground``) and keep the newest operation in ``operation``; ``requests`` takes what the
    controller must do ("land")."""

    tracker: PositionTracker | None
    operation: Operation | None
    requests: list[str]

    def takeoff(self, height: float, climb_speed: float = 0.0) -> Operation:
        """Climb to ``height`` [m] above where the vehicle armed, over where it is, and hold there."""
        if not height > 0.0:
            return refused("takeoff", f"height {height:g} m: expected above 0")
        self._catch_up("takeoff")
        if self.tracker is None and not self.returns and self.modes[0] not in ("emergency_stop", "failsafe"):
            # Before any odometry too (a stack still starting): the wait then counts from the first sample.
            until = None if self.last_t is None else self.last_t + ARM_WAIT_S
            op = Operation("takeoff", ["takeoff"], waits=(height, climb_speed, until))
            if self.operation is not None and self.operation.end(ABORTED, "preempted by takeoff"):
                self._say(0, "info", f"{self.operation.kind} preempted by takeoff")
            self.operation = op
            self._say(0, "info", f"takeoff: waiting up to {ARM_WAIT_S:g} s for the controller to arm")
            return op
        if self.ground is None or self.last_position is None:
            return self._begin("takeoff", [], [])           # refused: why
        x, y, _ = self.last_position[0]
        return self._begin("takeoff", [[x, y, self.ground[0, 2] + height]], ["takeoff"], climb_speed)

    def _takeoff_when_armed(self, op: Operation, t: float) -> None:
        """A takeoff that came before the arming: it starts once the mission does, or is refused at its wait's
        end."""
        height, climb_speed, until = op.waits
        if self.tracker is not None:
            op.waits = None
            x, y, _ = self.last_position[0]
            self._begin("takeoff", [[x, y, self.ground[0, 2] + height]], ["takeoff"], climb_speed, op=op)
        elif t > until:
            op.end(ABORTED, f"refused: the controller did not arm within {ARM_WAIT_S:g} s (mode {self.modes[0]})")

    def go_to(self, position, frame: str, speed: float = 0.0, face_goal: bool = False) -> Operation:
        """Fly to ``position`` [m] in ``frame`` (the odometry frame, or the map frame) and hold there; yaw kept,
        or turned to face the goal."""
        point, why = self.in_odom(position, frame)
        if why:
            return refused("goto", why)
        yaw = face(self.last_position[0], point) if face_goal and self.last_position is not None else None
        return self._begin("goto", [point], ["goal"], speed, yaw)

    def follow_path(self, positions, frames, ids, speed: float = 0.0) -> Operation:
        """Fly through ``positions`` (K, 3) [m], each in its frame, named ``ids`` (empty: "1", "2", ...),
        holding at the last."""
        ids = list(ids) or [str(i + 1) for i in range(len(positions))]
        if not positions:
            return refused("follow_path", "no poses")
        if len(ids) != len(positions):
            return refused("follow_path", f"{len(ids)} ids for {len(positions)} poses: expected one each")
        points = []
        for i, (position, frame) in enumerate(zip(positions, frames)):
            point, why = self.in_odom(position, frame)
            if why:
                return refused("follow_path", f"pose {ids[i]}: {why}")
            points.append(point)
        return self._begin("follow_path", points, ids, speed)

    def land(self, descent_speed: float = 0.0) -> Operation:
        """Descend where the vehicle is at ``descent_speed`` [m/s] to just above where it armed, then the
        controller's landing (0: the controller's at once, at its descent_rate); succeeds on touchdown."""
        if not 0.0 <= descent_speed <= 20.0:
            return refused("land", f"descent_speed {descent_speed:g} m/s: expected 0 to 20")
        self._catch_up("land")
        if self.ground is None or self.last_position is None:
            return self._begin("land", [], [])
        x, y, _ = self.last_position[0]
        op = self._begin("land", [[x, y, self.ground[0, 2]]], ["ground"], descent_speed, check=False)
        op.descent_speed = descent_speed
        if op.running and descent_speed == 0.0:
            self._hand_over(op)
        return op

    def cancel(self, op: Operation) -> bool:
        """Cancel ``op`` if it runs: the vehicle holds where it is now. A landing the controller flies already
        cannot be canceled (False)."""
        if op is self.operation and op.running and op.waits is not None:
            return op.end(CANCELED, "canceled before the controller armed")
        if op is not self.operation or not op.running or op.handed_over or self.tracker is None:
            return False
        here = self.last_position[0]
        self.tracker.fly_to(self.last_position[:, None, :], ["hold"])
        return op.end(CANCELED, f"canceled: holding at ({here[0]:.2f}, {here[1]:.2f}, {here[2]:.2f}) m")

    def land_refused(self, op: Operation, why: str) -> None:
        """The controller refused the landing ``op`` asked for."""
        if op.end(ABORTED, f"the controller refused to land: {why}") and self.tracker is not None:
            self.tracker.fly_to(self.last_position[:, None, :], ["hold"])

    def in_odom(self, position, frame: str) -> tuple[np.ndarray, str]:
        """``position`` in the odometry frame, and "" (or why it cannot be): ``frame`` is the odometry frame or
        the map frame, ``map_origin`` [m] from it (a fixed offset: there is no tf listener)."""
        odom, map_frame = self.p.get("odom_frame", "odom"), self.p.get("map_frame", "map")
        position = np.asarray(position, float)
        if frame == odom:
            return position, ""
        if frame == map_frame:
            return position + np.asarray(self.p.get("map_origin", [0.0, 0.0, 0.0]), float), ""
        return position, f"frame_id '{frame}' is neither the odometry frame '{odom}' nor the map frame '{map_frame}'"

    def from_odom(self, position, frame: str) -> np.ndarray:
        """``position`` [m] from the odometry frame into ``frame`` (as :meth:`in_odom` takes it)."""
        if frame == self.p.get("map_frame", "map"):
            return np.asarray(position, float) - np.asarray(self.p.get("map_origin", [0.0, 0.0, 0.0]), float)
        return np.asarray(position, float)

    def _begin(self, kind: str, points, ids: list[str], speed: float = 0.0, yaw_deg: float | None = None,
               check: bool = True, op: Operation | None = None) -> Operation:
        """Fly ``points`` (K, 3) in odom now, preempting the running operation (``op``: as that operation, which
        waited); refused (with why) when the controller is not armed, a point is out of the limits or the fence,
        or the speed out of range."""
        self._catch_up(kind)
        why = ""
        if self.tracker is None or self.returns or not len(points):
            why = ("the controller is not armed (mode " + self.modes[0] + ")" if not self.returns
                   else f"the controller is {self.modes[0]}: it lands")
        elif not (speed == 0.0 or 0.01 <= speed <= 20.0):
            why = f"speed {speed:g} m/s: expected 0 (the tracker's speed_limit) or 0.01 to 20"
        for name, point in zip(ids, points) if check and not why else ():
            why = why or self.fence.goal_refusal(np.asarray(point, float))
            if why:
                why = why if len(ids) == 1 else f"pose {name}: {why}"
        if why:
            if op is None:
                return refused(kind, why)
            op.end(ABORTED, f"refused: {why}")
            return op
        if self.operation is not None and self.operation is not op and self.operation.end(ABORTED,
                                                                                          f"preempted by {kind}"):
            self._say(0, "info", f"{self.operation.kind} preempted by {kind}")
        first = self.tracker.fly_to(points, ids, yaw_deg, speed or self.p["speed_limit"])
        op = op or Operation(kind, list(ids))
        op.first, op.arrivals_from = first, len(self.tracker.mission.arrivals[0])
        self.operation = op
        if self.last_position is not None:
            op.position = self.last_position[0].copy()
        return op

    def _catch_up(self, kind: str) -> None:
        """Armed, and no odometry sample since: the mission starts now, so that the operation can."""
        if self.tracker is None and self.flying and not self.returns and self.last_position is not None:
            self._start_mission(self.last_position, f"for a {kind} that came before the next odometry sample")

    def _follow_operation(self, position: np.ndarray) -> None:
        """The running operation after an odometry sample: done, or (a land) time to hand over."""
        op, trk = self.operation, self.tracker
        if op.kind == "land":
            if not op.handed_over and trk.carrot[0, 2] - self.ground[0, 2] < LAND_HANDOVER_M:
                self._hand_over(op)
        elif trk.index[0] >= op.first and trk.finished(0):
            op.end(SUCCEEDED)

    def progress_of(self, op: Operation) -> Operation:
        """``op`` with its progress filled in (vehicle 0's): the ids reached, the current one, the distance
        left along its targets [m]. On demand (feedback, results), not on every sample."""
        trk = self.tracker
        if trk is not None and op is self.operation and len(trk.mission.names) > op.first:
            i = int(trk.index[0])
            op.reached = [a.name for a in trk.mission.arrivals[0][op.arrivals_from:]]
            op.current_id = trk.mission.names[i] if op.running else op.current_id
            if not np.isnan(op.position).any():
                op.distance_left = path_left(op.position, trk.mission.points[0, i:] if op.running else [])
        return op

    def _hand_over(self, op: Operation) -> None:
        op.handed_over = True
        self.requests.append("land")

    def _operation_sees(self, mode: str) -> None:
        """Vehicle 0's controller changed mode: the running operation goes on, succeeds or is aborted."""
        op = self.operation
        if op is None or not op.running or mode == "armed":
            return
        if op.waits is not None and mode not in ("emergency_stop", "failsafe"):
            return                                  # a takeoff that waits for the arming waits on
        if op.kind == "land" and op.handed_over and mode in ("landing", "disarmed"):
            if mode == "disarmed":
                op.touchdown_altitude = float(self.last_position[0, 2]) if self.last_position is not None else math.nan
                op.end(SUCCEEDED)
            return
        op.end(ABORTED, f"the controller is {mode} now")

