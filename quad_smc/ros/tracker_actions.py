"""The position tracker's action servers: ``takeoff``, ``goto``, ``follow_path``, ``land`` (quad_smc_interfaces).

Goals become operations of the tracker's runtime (:mod:`quad_smc.mission.operations`), on the node's own
executor: every goal is accepted and, when the runtime refuses it (frame, geofence, altitude limits, not
armed), aborted at once with the reason in its result. Feedback goes out at 10 Hz of simulated time, on the
odometry samples' stamps; a cancel holds the vehicle where it is; a newer goal preempts the running one,
whose result says so. A landing asks the controller's ``land`` service for the touchdown.
"""
from __future__ import annotations

from geometry_msgs.msg import Point
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.task import Future
from std_srvs.srv import Trigger

from ..mission.operations import CANCELED, SUCCEEDED, Operation
from ..stack.names import ACTIONS

FEEDBACK_PERIOD_NS = 100_000_000      # 10 Hz of simulated time


def _point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


class TrackerActions:
    """The four action servers of ``node`` over its tracker ``runtime``. The node calls :meth:`after_sample`
    after every odometry sample (feedback, goals that ended, the controller's landing)."""

    def __init__(self, node, runtime):
        import quad_smc_interfaces.action as actions
        self.node, self.runtime = node, runtime
        self.types = {name: getattr(actions, kind) for name, kind in ACTIONS.items()}
        self.running: dict[int, tuple[Operation, object, Future, str]] = {}   # id(op) -> op, handle, future, name
        self.next_feedback_ns = 0
        self.land_client = node.create_client(Trigger, "land")
        self.servers = [ActionServer(node, self.types[name], name, self._executor_of(name),
                                     goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                     cancel_callback=self._cancel)
                        for name in ACTIONS]

    def destroy(self) -> None:
        for server in self.servers:
            server.destroy()

    def _executor_of(self, name: str):
        async def execute(goal_handle):
            op = self._begin(name, goal_handle.request)
            self._log(name, op, begun=True)
            if op.running:
                done = Future()
                self.running[id(op)] = (op, goal_handle, done, name)
                self._ask_controller()
                await done
            self.runtime.progress_of(op)
            {SUCCEEDED: goal_handle.succeed, CANCELED: goal_handle.canceled}.get(op.status, goal_handle.abort)()
            self._log(name, op)
            return self._result(name, op, goal_handle.request)
        return execute

    def _begin(self, name: str, goal) -> Operation:
        rt = self.runtime
        if name == "takeoff":
            return rt.takeoff(goal.height, goal.climb_speed)
        if name == "goto":
            p = goal.goal.pose.position
            return rt.go_to([p.x, p.y, p.z], goal.goal.header.frame_id, goal.speed,
                            face_goal=goal.yaw_mode == self.types["goto"].Goal.YAW_FACE_GOAL)
        if name == "follow_path":
            positions = [[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in goal.poses]
            return rt.follow_path(positions, [s.header.frame_id for s in goal.poses], list(goal.ids), goal.speed)
        return rt.land(goal.descent_speed)

    def _result(self, name: str, op: Operation, goal):
        result = self.types[name].Result(success=op.status == SUCCEEDED, message=op.message)
        if name == "takeoff":
            result.position = _point(op.position)
        elif name == "goto":
            result.position = _point(self.runtime.from_odom(op.position, goal.goal.header.frame_id))
        elif name == "follow_path":
            result.reached_ids = op.reached
        else:
            result.touchdown_altitude = float(op.touchdown_altitude)
        return result

    def _feedback(self, name: str, op: Operation, goal):
        feedback = self.types[name].Feedback()
        if name in ("takeoff", "land"):
            feedback.altitude = float(op.position[2])
        elif name == "goto":
            feedback.distance_left = float(op.distance_left)
            feedback.position = _point(self.runtime.from_odom(op.position, goal.goal.header.frame_id))
        else:
            feedback.current_id, feedback.distance_left = op.current_id, float(op.distance_left)
        return feedback

    def _cancel(self, goal_handle) -> CancelResponse:
        for op, handle, _, _ in self.running.values():
            if handle is goal_handle and self.runtime.cancel(op):
                self._settle()
                return CancelResponse.ACCEPT
        return CancelResponse.REJECT

    def after_sample(self, stamp_ns: int) -> None:
        """After an odometry sample stamped ``stamp_ns``: feedback when due, ended goals settled, the
        controller asked to land when a landing hands over."""
        self._ask_controller()
        if self.running and stamp_ns >= self.next_feedback_ns:
            self.next_feedback_ns = stamp_ns - stamp_ns % FEEDBACK_PERIOD_NS + FEEDBACK_PERIOD_NS
            for op, handle, _, name in self.running.values():
                if op.running:
                    handle.publish_feedback(self._feedback(name, self.runtime.progress_of(op), handle.request))
        self._settle()

    def mode_changed(self) -> None:
        """The controller's mode changed: goals it ended are settled."""
        self._settle()

    def _settle(self) -> None:
        """Wake the goals whose operation ended (preempted, canceled, done, aborted)."""
        for key, (op, _, done, _) in list(self.running.items()):
            if not op.running:
                del self.running[key]
                done.set_result(op.status)

    def _ask_controller(self) -> None:
        """A landing that hands over: the controller's ``land`` service (its refusal aborts the landing)."""
        rt = self.runtime
        while rt.requests:
            rt.requests.pop(0)
            op = rt.operation
            if not self.land_client.service_is_ready():
                rt.land_refused(op, f"no service {self.land_client.srv_name}")
                continue
            self.land_client.call_async(Trigger.Request()).add_done_callback(
                lambda future, op=op: self._answered(op, future))

    def _answered(self, op: Operation, future) -> None:
        reply = future.result()
        if reply is not None and not reply.success:
            self.runtime.land_refused(op, reply.message)
            self._settle()

    def _log(self, name: str, op: Operation, begun: bool = False) -> None:
        log = self.node.get_logger()        # one call site per severity: rclpy refuses to mix them
        if begun and op.running:
            log.info(f"{name}: flying to {', '.join(op.ids)}")
        elif begun:
            log.warning(f"{name}: {op.message}")
        elif op.status == SUCCEEDED:
            log.info(f"{name}: succeeded")
        elif not op.message.startswith("refused"):
            log.warning(f"{name}: {op.status}: {op.message}")
