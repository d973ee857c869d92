"""The position tracker between two odometry samples, with no ROS in it.

:class:`TrackerRuntime` runs the mission (:class:`~quad_smc.mission.tracker.PositionTracker`)
while the controller is armed, holds the vehicle where it is otherwise, gives
the geofence verdict on every sample, flies a vehicle whose controller failed
safe back inside the fence, and refuses goals the fence or the altitude limits
forbid. The ``position_tracker`` node and the offline simulation both call it::

    runtime.controller_mode(mode)                 # the controller's mode, on every change
    setpoint = runtime.odometry(t, p, q, v)       # (N, 4) roll, pitch, yaw [rad], z [m], or None
    op = runtime.go_to([1, 0, 1], "odom")         # an operation (mission.operations): what an action asks

Batch-first: N vehicles fly the same mission; each has its own way back. Operations steer every vehicle
alike and report vehicle 0's progress (the node flies one).
"""
from __future__ import annotations

import math

import numpy as np

from ..control.safety import DESCENDING
from .geofence import Geofence
from .operations import ABORTED, ARM_WAIT_S, Operation, Operations
from .tracker import REFUSED, PositionTracker, _unit, return_tracker


class TrackerRuntime(Operations):
    def __init__(self, params: dict, gravity: float, batch: int = 1, start_on_arming: bool = True):
        self.p, self.gravity, self.batch = params, gravity, batch
        self.fence = Geofence(params)
        self.tracker: PositionTracker | None = None      # the mission, None: not running
        self.returns: dict[int, PositionTracker] = {}    # vehicles flying back inside after a failsafe
        self.flying = not start_on_arming                # the controller flies the mission's setpoints
        self.modes = ["unknown"] * batch
        self.breaches: list[str | None] = [None] * batch  # the last verdict of each ("" inside)
        self.rejected = 0
        self.goals_refused, self.goal_refusal = 0, ""
        self.last_position: np.ndarray | None = None
        self.reported = 0                                 # arrivals reported so far (vehicle 0)
        self.missions_started = 0
        self.events: list[tuple[str, str]] = []
        self.position = np.zeros((batch, 3))              # the setpoint's reference point [m]
        self.orientation = np.tile([1.0, 0.0, 0.0, 0.0], (batch, 1))    # ... and its attitude (w, x, y, z)
        self._setpoint = np.zeros((batch, 4))
        self._q_unit = np.zeros((batch, 4))
        self._last_position = np.zeros((batch, 3))       # what last_position is after a fused sample
        self._no_operation = np.zeros(3)                 # the fused kernel's vehicle 0 position, with no operation
        self._inside = [""] * batch                      # every vehicle inside the geofence (never changed)
        self.operation: Operation | None = None          # the newest operation (mission.operations)
        self.ground: np.ndarray | None = None            # where the vehicles armed (N, 3) [m]
        self.requests: list[str] = []                    # for the controller, taken by the node: "land"
        self.last_t: float | None = None                 # the newest odometry sample's time [s]

    def start(self, position) -> None:
        """Start the mission now from ``position`` (N, 3), without waiting for arming or odometry."""
        self.flying = True
        self._begin_mission(np.asarray(position, float))

    def _start_mission(self, position: np.ndarray, when: str) -> None:
        self._begin_mission(position)
        self.reported = 0
        self.missions_started += 1
        self._say(0, "info", f"mission '{self.p['mission']}' starts at ({position[0, 0]:.2f}, "
                  f"{position[0, 1]:.2f}, {position[0, 2]:.2f}) m, {when}")

    def _begin_mission(self, position: np.ndarray) -> None:
        self.tracker = PositionTracker(self.p, position, self.gravity)
        self.ground = position.copy()
        names = [n for n, shown in zip(self.tracker.mission.names, self.tracker.mission.reported) if shown]
        if names:                   # mission none: an operation waiting for the arming goes on
            if self.operation is not None:
                self.operation.end(ABORTED, "preempted by the mission")
            self.operation = Operation("mission", names)

    def retune(self, params: dict) -> None:
        self.p, self.fence = params, Geofence(params)
        if self.tracker is not None:
            self.tracker.p = params

    @property
    def returning(self) -> bool:
        return bool(self.returns)

    def controller_mode(self, mode: str, row: int | None = None) -> bool:
        """The controller's mode (of every vehicle, or of ``row``): the mission runs while armed, stops
        otherwise, and a failsafe flies the vehicle back inside the fence. True when the mission started,
        stopped or turned back (what the node reports at once)."""
        rows = range(self.batch) if row is None else [row]
        changed = False
        for n in rows:
            if self.modes[n] == mode:
                continue
            self.modes[n] = mode
            if mode in DESCENDING and self.last_position is not None and n not in self.returns:
                changed = True
                self.returns[n] = return_tracker(self.p, self.fence, self.last_position[n], self.gravity)
                point = self.returns[n].mission.points[0, -1]
                self._say(n, "warning" if mode == "failsafe" else "info",
                          f"controller {mode}: holding at ({point[0]:.2f}, {point[1]:.2f}) m, inside the geofence, "
                          "while it lands")
            elif mode not in DESCENDING:
                self.returns.pop(n, None)
        if row in (None, 0):
            self._operation_sees(mode)
        armed = any(m == "armed" for m in self.modes)
        if armed != self.flying:
            changed = True
            self.flying = armed
            if armed:
                self._say(0, "info", "controller armed: the mission starts at the next odometry sample")
            elif self.tracker is not None:
                self.tracker = None
                self._say(0, "info", f"controller {mode}: mission stopped, holding the vehicle where it is; "
                          "it restarts on the next arming")
        return changed

    def hold(self, why: str) -> None:
        """Every vehicle holds where it is now, whatever it was flying (a fleet's separation breach): the
        running operation aborts with ``why``."""
        if self.operation is not None and self.operation.running:
            self.operation.end(ABORTED, why)
        if self.tracker is not None and self.last_position is not None:
            self.tracker.fly_to(self.last_position[:, None, :], ["hold"])
        self._say(0, "warning", f"holding: {why}")

    def _say(self, n: int, level: str, text: str) -> None:
        self.events.append((level, text if self.batch == 1 else f"vehicle {n}: {text}"))

    def odometry(self, t: float, position, orientation_in, velocity) -> np.ndarray | None:
        """Odometry of every vehicle (position (N,3), orientation (N,4) w first, body velocity (N,3)) in,
        the setpoints (N, 4) out; None when refused (not finite, not a unit quaternion)."""
        position, velocity = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
        if self.tracker is not None and self.flying and not self.returns:
            fused = self._fused(t, position, np.asarray(orientation_in, dtype=float), velocity)
            if fused is not False:
                return fused
        orientation = self._q_unit
        if not _unit(position, np.asarray(orientation_in, dtype=float), velocity, orientation):
            self.rejected += 1
            return None
        self.last_position, self.last_t = position.copy(), t
        op = self.operation
        if op is not None:
            op.position[:] = position[0]
            if op.waits is not None and op.waits[2] is None:     # sent before any odometry: the wait starts
                op.waits = (*op.waits[:2], t + ARM_WAIT_S)
            if op.waits is not None and op.running and not self.flying and t > op.waits[2]:
                self._takeoff_when_armed(op, t)          # refused: the arming did not come
        if self.fence.p["fence.enabled"]:
            self.breaches = self.fence.breaches(position)
        elif self.breaches[0] != "":
            self.breaches = [""] * self.batch
        out = self._setpoint
        if not self.flying and not self.returns:
            # Hold: level at the vehicle's position (the carrot a mission would start from).
            yaw = math.radians(self.p["yaw_deg"])
            self.position[:] = position
            self.orientation[:] = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
            out[:, :3], out[:, 2], out[:, 3] = 0.0, yaw, position[:, 2]
            return out
        if self.flying and self.tracker is None:
            self._start_mission(position, f"t = {t:.3f} s")
        if self.tracker is not None:
            out[:] = self.tracker.update(t, position, orientation, velocity)
            self.position[:] = self.tracker.carrot
            self.orientation[:] = self.tracker.setpoint_orientation
            if op is not None and op.running and op.waits is not None:
                self._takeoff_when_armed(op, t)          # armed now: it starts
            elif op is not None and op.running:
                self._follow_operation(position[0])
        for n, trk in self.returns.items():
            out[n] = trk.update(t, position[n:n + 1], orientation[n:n + 1], velocity[n:n + 1])[0]
            self.position[n], self.orientation[n] = trk.carrot[0], trk.setpoint_orientation[0]
        return out

    def _fused(self, t: float, position: np.ndarray, orientation: np.ndarray, velocity: np.ndarray):
        """:meth:`odometry` of a running mission flown by the tracker alone (no way back, no takeoff waiting for
        the arming, no landing) in one compiled call (:func:`.tracker._tracked`): the same numbers in the same
        order. False when it is not such a sample (then the stages take it)."""
        op, trk = self.operation, self.tracker
        if op is not None and (op.waits is not None or op.kind == "land"):
            return False
        code, outside = trk.track_into(t, position, orientation, velocity, self._q_unit, self._last_position,
                                       self._no_operation if op is None else op.position, self.fence.limits,
                                       self._setpoint, self.position, self.orientation)
        if code == REFUSED:
            self.rejected += 1
            return None
        self.last_position, self.last_t = self._last_position, t
        if outside:
            self.breaches = self.fence.breaches(position)
        elif self.breaches is not self._inside:
            self.breaches = self._inside
        if op is not None and op.running:
            self._follow_operation(position[0])
        return self._setpoint

    def new_arrivals(self) -> list:
        """Vehicle 0's waypoint arrivals since the last call."""
        if self.tracker is None:
            return []
        arrivals = self.tracker.mission.arrivals[0]
        new, self.reported = arrivals[self.reported:], len(arrivals)
        return new

    def goal(self, position, orientation, frame: str, expected_frame: str) -> str:
        """A hover goal at run time (the ``goal`` topic): an operation of kind ``goal``; "" when taken, else why
        not."""
        refusal = self.fence.goal_refusal(np.asarray(position, float), np.asarray(orientation, float), frame,
                                          expected_frame)
        if not refusal:
            from quad_sim.rotation import quat_to_euler
            yaw = math.degrees(float(quat_to_euler(np.array([orientation], float))[0, 2]))
            op = self._begin("goal", [position], ["goal"], yaw_deg=yaw)
            refusal = op.message[len("refused: "):] if op.status == ABORTED else ""
        if refusal:
            self.goals_refused += 1
            self.goal_refusal = refusal
        return refusal

    def progress(self) -> tuple[str, dict]:
        """Vehicle 0's mission report: a message and /diagnostics key-values."""
        values = {"mission": self.p["mission"], "rejected_odom": str(self.rejected),
                  "controller_mode": self.modes[0], "missions_started": str(self.missions_started),
                  "goals_refused": str(self.goals_refused),
                  "goal_refusal": self.goal_refusal}
        if self.operation is not None:
            op = self.operation
            values.update(operation=op.kind, operation_status=op.status, operation_message=op.message)
        trk = self.returns.get(0) or self.tracker
        if trk is None:
            return ("waiting for odometry" if self.flying else "holding: waiting for the controller to arm"), values
        mission, done = trk.mission, bool(trk.done[0])
        target = mission.names[trk.index[0]]
        values["target"], values["done"] = target, str(done).lower()
        for a in mission.arrivals[0]:
            values[f"waypoint {a.name}"] = (f"arrival_s={a.arrival_s:.3f} error_m={a.error_m:.4f} "
                                            f"max_error_m={a.max_error_m:.4f}")
        return f"target {target}" + (" (done)" if done else ""), values
