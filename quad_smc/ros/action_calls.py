"""`quad-smc takeoff | goto | follow | land`: the position tracker's actions from a shell.

What `ros2 action send_goal --feedback` does on a ROS install: wait for the action server, send the goal,
print a progress line from the feedback (at most one a second), and end with the result: exit 0 on success,
1 with the reason when the goal is refused, aborted, preempted or canceled elsewhere; Ctrl-C cancels the
goal (the vehicle holds where it is) and exits 130. The domain comes from ROS_DOMAIN_ID unless ``--domain``.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

from quad_sim.config import ConfigError

PROGRESS_PERIOD_S = 1.0       # a progress line at most this often [s, wall]
GONE_S = 10.0                 # the server unseen this long while a goal runs: it went away [s, wall]


def describe(name: str, feedback) -> str:
    """One progress line of action ``name``'s feedback."""
    if name in ("takeoff", "land"):
        return f"altitude {feedback.altitude:.2f} m"
    if name == "goto":
        p = feedback.position
        return f"at ({p.x:.2f}, {p.y:.2f}, {p.z:.2f}) m, {feedback.distance_left:.2f} m to go"
    return f"flying to {feedback.current_id}, {feedback.distance_left:.2f} m left"


def outcome(name: str, result) -> str:
    """What the result says, in words."""
    if not result.success:
        return result.message or "failed"
    if name in ("takeoff", "goto"):
        p = result.position
        return f"holding at ({p.x:.2f}, {p.y:.2f}, {p.z:.2f}) m"
    if name == "follow_path":
        return "reached " + ", ".join(result.reached_ids)
    return f"touchdown at altitude {result.touchdown_altitude:.3f} m"


def actions():
    """``quad_smc_interfaces.action``; not built here: a ConfigError saying why (what `make` wrote)."""
    try:
        import quad_smc_interfaces.action as built
    except ImportError:
        why = Path(sys.prefix, ".interfaces-missing")      # interfaces/build.py's MISSING
        raise ConfigError("the actions need quad_smc_interfaces, which is not built in this environment: " +
                          (why.read_text().strip() if why.exists() else "`make` builds it (cmake and a C/C++ "
                                                                         "compiler)")) from None
    return built


def send(name: str, goal, namespace: str = "/quad", domain: int | None = None, timeout: float = 10.0,
         out=sys.stdout) -> int:
    """Send ``goal`` to the tracker's action ``name`` and follow it to its end; the exit status."""
    import rclpy
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from ..stack.names import ACTIONS

    if domain is not None and not 0 <= domain <= 232:
        raise ConfigError(f"--domain: expected a ROS domain id from 0 to 232, got {domain}")
    server = f"{namespace.rstrip('/')}/{name}"
    where = f"ROS domain {domain if domain is not None else os.environ.get('ROS_DOMAIN_ID', '0')}"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(f"quad_smc_{name}_{os.getpid()}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = ActionClient(node, getattr(actions(), ACTIONS[name]), server)
        if not client.wait_for_server(timeout_sec=timeout):
            raise ConfigError(f"no action server {server} in {where} within {timeout:g} s: is the position_tracker "
                              "running there (same ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE)?")
        last_line = [0.0]

        def on_feedback(message) -> None:
            if time.monotonic() - last_line[0] >= PROGRESS_PERIOD_S:
                last_line[0] = time.monotonic()
                print(f"{name}: {describe(name, message.feedback)}", file=out, flush=True)

        def until(future, what: str, interruptible: bool = True):
            seen = time.monotonic()
            while not future.done():
                if interruptible and interrupted:
                    raise KeyboardInterrupt
                executor.spin_once(timeout_sec=0.1)
                if client.server_is_ready():
                    seen = time.monotonic()
                elif time.monotonic() - seen > GONE_S:
                    raise ConfigError(f"{server} in {where} went away {what}")
            return future.result()

        # Ctrl-C as a flag the waits look at: a KeyboardInterrupt raised where the signal lands (a feedback
        # callback inside the executor, a finalizer) can be swallowed there, and the goal would fly on.
        interrupted = []
        previous = _on_sigint(lambda signum, frame: interrupted.append(signum))
        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        try:
            handle = until(sent, "before answering the goal")
            if not handle.accepted:
                print(f"{name}: rejected by {server}", file=out)
                return 1
            answer = until(handle.get_result_async(), "before the result")
        except KeyboardInterrupt:
            # Also before the goal's answer was taken: its first feedback may come in the same spin.
            print(f"{name}: Ctrl-C: canceling the goal", file=out, flush=True)
            handle = until(sent, "before answering the goal", interruptible=False)
            if not handle.accepted:
                print(f"{name}: rejected by {server}", file=out)
                return 130
            until(handle.cancel_goal_async(), "before answering the cancel", interruptible=False)
            answer = until(handle.get_result_async(), "before the result", interruptible=False)
            print(f"{name}: {GOAL_STATES.get(answer.status, answer.status)}: {outcome(name, answer.result)}", file=out)
            return 130
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        ok = answer.status == GoalStatus.STATUS_SUCCEEDED and answer.result.success
        print(f"{name}: {GOAL_STATES.get(answer.status, answer.status)}: {outcome(name, answer.result)}", file=out)
        return 0 if ok else 1
    finally:
        context.try_shutdown()


GOAL_STATES = {4: "succeeded", 5: "canceled", 6: "aborted"}     # action_msgs/GoalStatus


def _on_sigint(handler):
    """``handler`` for SIGINT from now on; the handler to put back after, or None when it could not be set
    (not the main thread, whose Ctrl-C it is). One Python did not set is put back as Python's own."""
    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:
        return None
    return signal.default_int_handler if previous is None else previous


def takeoff_goal(height: float, climb_speed: float):
    Takeoff = actions().Takeoff
    return Takeoff.Goal(height=height, climb_speed=climb_speed)


def goto_goal(x: float, y: float, z: float, frame: str, speed: float, face_goal: bool):
    from geometry_msgs.msg import PoseStamped
    GoTo = actions().GoTo
    goal = PoseStamped()
    goal.header.frame_id = frame
    goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = x, y, z
    return GoTo.Goal(goal=goal, speed=speed, yaw_mode=GoTo.Goal.YAW_FACE_GOAL if face_goal else GoTo.Goal.YAW_KEEP)


def follow_goal(path_file, speed: float | None):
    """The FollowPath goal of a path file (mission.paths); ``speed`` None: the file's."""
    from geometry_msgs.msg import PoseStamped
    FollowPath = actions().FollowPath

    from ..mission.paths import read_path_file
    path = read_path_file(path_file)
    poses = []
    for x, y, z in path.points:
        pose = PoseStamped()
        pose.header.frame_id = path.frame
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        poses.append(pose)
    return FollowPath.Goal(poses=poses, ids=path.ids, speed=path.speed if speed is None else speed)


def land_goal(descent_speed: float):
    Land = actions().Land
    return Land.Goal(descent_speed=descent_speed)
