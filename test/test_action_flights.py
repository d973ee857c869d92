"""The tracker's actions over real DDS, in lockstep: a path through A-D with its feedback, a refusal, a cancel that
holds, a goal that preempts, a landing (mission none: the vehicle armed on the ground waits for them)."""
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import quad_smc_actions
from ros_harness import graph, next_domain, probe, ros_env, standard_stack

PATH = {"A": (1.5, 0.0, 1.0), "B": (1.5, 1.5, 1.0), "C": (0.0, 1.5, 1.0), "D": (0.0, 0.0, 1.0)}
ROOT = Path(__file__).resolve().parents[1]
GOAL_TIMEOUT_S = 240.0       # wall: a path flies in a few seconds in lockstep, a loaded host takes longer


class Vehicle:
    """The probe's view of one vehicle: odometry, simulated time, and the tracker's four action clients."""

    def __init__(self, p):
        from nav_msgs.msg import Odometry
        from rclpy.action import ActionClient
        from rclpy.qos import qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        self.p, self.actions = p, quad_smc_actions()
        self.position, self.sim_s = np.full(3, np.nan), 0.0
        self.clients = {name: ActionClient(p.node, getattr(self.actions, kind), f"/quad/{name}")
                        for name, kind in (("takeoff", "Takeoff"), ("goto", "GoTo"), ("follow_path", "FollowPath"),
                                           ("land", "Land"))}
        p.node.create_subscription(Odometry, "/quad/odom", self._on_odom, qos_profile_sensor_data)
        p.node.create_subscription(Clock, "/clock", self._on_clock, qos_profile_sensor_data)

    def _on_odom(self, m) -> None:
        q = m.pose.pose.position
        self.position = np.array([q.x, q.y, q.z])

    def _on_clock(self, m) -> None:
        self.sim_s = m.clock.sec + m.clock.nanosec * 1e-9

    def send(self, name: str, goal, feedback: list | None = None):
        """The goal's handle, once accepted; ``feedback`` gets each feedback message."""
        client = self.clients[name]
        assert self.p.spin_until(client.server_is_ready, 60.0), f"no action server {name}"
        sent = client.send_goal_async(goal, feedback_callback=None if feedback is None else
                                      lambda m: feedback.append(m.feedback))
        assert self.p.spin_until(sent.done, 30.0), f"{name}: no answer to the goal"
        handle = sent.result()
        assert handle.accepted
        return handle

    def result(self, handle):
        future = handle.get_result_async()
        assert self.p.spin_until(future.done, GOAL_TIMEOUT_S), "no result"
        return future.result()

    def fly(self, name: str, goal, feedback: list | None = None):
        return self.result(self.send(name, goal, feedback))

    def wait_sim(self, seconds: float) -> None:
        end = self.sim_s + seconds
        assert self.p.spin_until(lambda: self.sim_s >= end, GOAL_TIMEOUT_S)

    def path_goal(self):
        from geometry_msgs.msg import PoseStamped
        poses = []
        for x, y, z in PATH.values():
            pose = PoseStamped()
            pose.header.frame_id = "odom"
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
            poses.append(pose)
        return self.actions.FollowPath.Goal(poses=poses, ids=list(PATH))

    def goto_goal(self, x: float, y: float, z: float):
        goal = self.actions.GoTo.Goal()
        goal.goal.header.frame_id = "odom"
        goal.goal.pose.position.x, goal.goal.pose.position.y, goal.goal.pose.position.z = x, y, z
        return goal


def changes(values: list) -> list:
    return [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]


def armed_on_the_ground(g, p) -> Vehicle:
    standard_stack(g, trk={"mission": "none"})
    vehicle = Vehicle(p)
    p.arm()
    result = vehicle.fly("takeoff", vehicle.actions.Takeoff.Goal(height=1.0))
    assert result.status == 4 and result.result.success, result.result.message
    assert abs(result.result.position.z - 1.0) < 0.15
    return vehicle


@pytest.mark.graph
def test_follow_path_reaches_a_to_d_with_feedback_in_order_at_10_hz_and_a_goal_outside_the_fence_is_refused(
        tmp_path):
    with graph(tmp_path) as g, probe(g.domain) as p:
        vehicle = armed_on_the_ground(g, p)
        refused = vehicle.fly("goto", vehicle.goto_goal(500.0, 0.0, 1.0))
        assert refused.status == 6 and not refused.result.success                # aborted at once
        assert refused.result.message.startswith("refused: outside the geofence"), refused.result.message
        feedback = []
        handle = vehicle.send("follow_path", vehicle.path_goal(), feedback)
        begun = vehicle.sim_s
        done = vehicle.result(handle)
        flown = vehicle.sim_s - begun
        assert done.status == 4 and done.result.success, done.result.message
        assert list(done.result.reached_ids) == list(PATH)
        assert changes([f.current_id for f in feedback]) == list(PATH)
        assert feedback[-1].distance_left < 0.2 < feedback[0].distance_left
        # One a tenth of a second of simulated time (the clock seen here lags a little at both ends).
        assert 8.0 * flown <= len(feedback) <= 12.0 * flown + 2, (len(feedback), flown)
        assert np.linalg.norm(vehicle.position - PATH["D"]) < 0.15
        # The command line: its progress from the feedback; Ctrl-C cancels the goal and exits 130.
        follow = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "follow", str(ROOT / "config" / "paths" /
                                   "abcd.yaml"), "--speed", "0.3"], env=ros_env(g.domain), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        try:
            first = follow.stdout.readline()
            follow.send_signal(signal.SIGINT)
            out, err = follow.communicate(timeout=60)
        finally:
            follow.kill()
        assert first.startswith("follow_path: flying to A, ") and first.endswith(" m left\n"), (first, err)
        assert follow.returncode == 130, (follow.returncode, out, err)
        assert out.splitlines()[-1].startswith("follow_path: canceled: canceled: holding at ("), (out, err)


@pytest.mark.graph
def test_a_cancel_holds_where_the_vehicle_was_a_goto_preempts_the_path_and_land_touches_down(tmp_path):
    with graph(tmp_path) as g, probe(g.domain) as p:
        vehicle = armed_on_the_ground(g, p)
        feedback = []
        handle = vehicle.send("follow_path", vehicle.path_goal(), feedback)
        assert p.spin_until(lambda: feedback and feedback[-1].current_id == "B", GOAL_TIMEOUT_S)
        canceling = handle.cancel_goal_async()
        assert p.spin_until(canceling.done, 30.0) and canceling.result().goals_canceling
        canceled = vehicle.result(handle)
        assert canceled.status == 5 and not canceled.result.success
        held = re.fullmatch(r"canceled: holding at \(([-0-9.]+), ([-0-9.]+), ([-0-9.]+)\) m", canceled.result.message)
        assert held, canceled.result.message
        vehicle.wait_sim(8.0)
        assert np.linalg.norm(vehicle.position - np.array(held.groups(), float)) < 0.1, vehicle.position

        feedback = []
        path = vehicle.send("follow_path", vehicle.path_goal(), feedback)
        assert p.spin_until(lambda: feedback and feedback[-1].current_id == "B", GOAL_TIMEOUT_S)
        goto = vehicle.send("goto", vehicle.goto_goal(0.0, 0.0, 1.5))
        preempted = vehicle.result(path)
        assert preempted.status == 6 and preempted.result.message == "preempted by goto", preempted.result.message
        assert list(preempted.result.reached_ids) == ["A"]
        arrived = vehicle.result(goto)
        assert arrived.status == 4 and np.allclose([arrived.result.position.x, arrived.result.position.y,
                                                    arrived.result.position.z], [0.0, 0.0, 1.5], atol=0.15)

        landed = vehicle.fly("land", vehicle.actions.Land.Goal(descent_speed=0.5))
        assert landed.status == 4 and landed.result.success, landed.result.message
        assert landed.result.touchdown_altitude < 0.1 and vehicle.position[2] < 0.1
        again = vehicle.fly("takeoff", vehicle.actions.Takeoff.Goal(height=1.0))    # disarmed: refused after a wait
        assert not again.result.success and "did not arm within 10 s" in again.result.message, again.result.message


def readme_action_commands() -> list[str]:
    """The README's block that drives the vehicle by actions: its `quad-smc` lines, comments cut."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = next(b.split("```")[0] for b in text.split("```sh\n")[1:] if "fly --mission none" in b.split("```")[0])
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.startswith(".venv/bin/quad-smc")]


@pytest.mark.flight
def test_the_readme_drives_the_vehicle_by_actions_as_written(tmp_path):
    """README's commands, in real time: fly armed on the ground, takeoff, goto, a refused goto, land; each
    exits as the README says and fly's summary ends landed near (1, 0). The one change: --duration 45
    instead of 90, so the test waits less for fly's end."""
    import shlex
    commands = readme_action_commands()
    assert [c.split()[1:3] for c in commands] == [["fly", "--mission"], ["takeoff", "1.0"], ["goto", "1"],
                                                  ["goto", "500"], ["land"]], commands
    domain = next_domain()
    fly_argv = [{"42": str(domain), "90": "45"}.get(w, w) for w in shlex.split(commands[0])[1:] if w != "&"]
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    fly = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", *fly_argv], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        outs = [subprocess.run([sys.executable, "-m", "quad_smc.cli", *shlex.split(c)[1:]], env=env,
                               capture_output=True, text=True, timeout=120) for c in commands[1:]]
        stdout, stderr = fly.communicate(timeout=240)
    finally:
        if fly.poll() is None:
            fly.send_signal(signal.SIGINT)
            fly.wait(timeout=60)
    codes = [o.returncode for o in outs]
    assert codes == [0, 0, 1, 0], [(o.returncode, o.stdout[-500:], o.stderr[-500:]) for o in outs]
    assert outs[0].stdout.splitlines()[-1].startswith("takeoff: succeeded: holding at"), outs[0].stdout
    assert "takeoff: altitude" in outs[0].stdout                                       # progress from the feedback
    assert "outside the geofence" in outs[2].stdout.splitlines()[-1], outs[2].stdout
    assert outs[3].stdout.splitlines()[-1].startswith("land: succeeded: touchdown at altitude"), outs[3].stdout
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert fly.returncode == 0 and summary["ok"] and summary["landed"], (summary, stderr[-1000:])
    assert np.linalg.norm(np.array(summary["final_position_m"][:2]) - [1.0, 0.0]) < 0.1, summary["final_position_m"]
