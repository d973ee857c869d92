"""The tracker's operations (what the actions ask), ROS-free: a vehicle that flies its setpoint's reference point
exactly, so the tracker's own bookkeeping is what is tested (the ROS flights are in test_ros_graph.py)."""
from pathlib import Path

import numpy as np
import pytest

from quad_smc.mission.operations import ABORTED, CANCELED, SUCCEEDED, path_left
from quad_smc.mission.runtime import TrackerRuntime
from quad_smc.mission.tracker import TRACKER_SCHEMA
from quad_smc.stack.parameters import TRACKER_NODE_SCHEMA
from quad_sim.config import validate

pytestmark = pytest.mark.unit

LEVEL = [[1.0, 0.0, 0.0, 0.0]]
PATH = {"A": [1.5, 0.0, 1.0], "B": [1.5, 1.5, 1.0], "C": [0.0, 1.5, 1.0], "D": [0.0, 0.0, 1.0]}


class Kinematic:
    """A runtime armed on the ground at the origin (mission none), and a vehicle that is where its carrot is."""

    def __init__(self, **params):
        values = validate(TRACKER_NODE_SCHEMA, {"mission": "none", "hold_time": 0.5, **params})
        self.rt, self.t = TrackerRuntime(values, 9.81), 0.0
        self.rt.controller_mode("armed")
        self.fly(0.02)

    def fly(self, seconds: float, until=None) -> None:
        for _ in range(round(seconds / 0.01)):
            self.t += 0.01
            here = self.rt.position.copy() if self.rt.tracker is not None else self.rt.last_position
            self.rt.odometry(self.t, here if here is not None else [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
            if until is not None and until():
                return

    @property
    def here(self) -> np.ndarray:
        return self.rt.last_position[0]


def test_mission_none_holds_where_it_armed_until_an_operation_comes():
    k = Kinematic()
    k.fly(2.0)
    assert np.allclose(k.here, 0.0) and k.rt.operation is None
    assert k.rt.tracker.mission.names == ["start"]


def test_takeoff_then_goto_succeed_where_they_were_sent():
    k = Kinematic()
    takeoff = k.rt.takeoff(1.0)
    assert takeoff.running, takeoff.message
    k.fly(20.0, until=lambda: not takeoff.running)
    assert takeoff.status == SUCCEEDED and abs(k.here[2] - 1.0) < 0.15
    goto = k.rt.go_to([1.0, 0.0, 1.0], "odom", speed=1.0, face_goal=True)
    assert goto.running and abs(k.rt.tracker.p["yaw_deg"]) < 1e-9          # (1, 0) from (0, 0): east
    k.fly(20.0, until=lambda: not goto.running)
    assert goto.status == SUCCEEDED and np.linalg.norm(k.here - [1.0, 0.0, 1.0]) < 0.15


def test_follow_path_reaches_every_pose_in_order_and_reports_the_distance_left():
    k = Kinematic()
    k.rt.takeoff(1.0)
    k.fly(20.0, until=lambda: not k.rt.operation.running)
    op = k.rt.follow_path(list(PATH.values()), ["odom"] * 4, list(PATH))
    k.rt.progress_of(op)
    assert op.current_id == "A"
    assert op.distance_left == pytest.approx(path_left(k.here, list(PATH.values())))
    seen = []
    k.fly(120.0, until=lambda: (seen.append(k.rt.progress_of(op).current_id), not op.running)[1])
    assert op.status == SUCCEEDED and op.reached == list(PATH)
    assert [i for n, i in enumerate(seen) if n == 0 or seen[n - 1] != i] == list(PATH)


def test_a_cancel_holds_where_the_vehicle_was_and_a_newer_goal_preempts():
    k = Kinematic()
    k.rt.takeoff(1.0)
    k.fly(20.0, until=lambda: not k.rt.operation.running)
    path = k.rt.follow_path(list(PATH.values()), ["odom"] * 4, [])
    k.fly(3.0)
    assert k.rt.cancel(path) and path.status == CANCELED and "holding at" in path.message
    there = k.here.copy()
    k.fly(10.0)
    assert np.linalg.norm(k.here - there) < 0.1
    path = k.rt.follow_path(list(PATH.values()), ["odom"] * 4, [])
    k.fly(3.0)
    goto = k.rt.go_to([0.0, 0.0, 1.5], "odom")
    assert path.status == ABORTED and path.message == "preempted by goto" and goto.running
    assert not k.rt.cancel(path)                         # ended: nothing to cancel


def test_goals_outside_the_fence_or_limits_or_in_an_unknown_frame_are_refused_with_the_reason():
    k = Kinematic()
    assert "not armed" not in k.rt.takeoff(1.0).message
    for op, words in ((k.rt.go_to([500.0, 0.0, 1.0], "odom"), "outside the geofence"),
                      (k.rt.go_to([0.0, 0.0, 1.0], "base_link"), "frame_id 'base_link'"),
                      (k.rt.takeoff(-1.0), "height -1 m"),
                      (k.rt.go_to([0.0, 0.0, 1.0], "odom", speed=99.0), "speed 99"),
                      (k.rt.follow_path([[0.0, 0.0, 1.0], [0.0, 0.0, 900.0]], ["odom"] * 2, ["p", "q"]),
                       "pose q: altitude 900.00 m above max_altitude")):
        assert op.status == ABORTED and op.message.startswith("refused: ") and words in op.message, op.message
    assert k.rt.operation.kind == "takeoff" and k.rt.operation.running     # a refusal preempts nothing


def test_the_map_frame_is_odom_moved_by_map_origin():
    k = Kinematic(map_origin=[1.0, 2.0, 0.0])
    k.rt.takeoff(1.0)
    k.fly(20.0, until=lambda: not k.rt.operation.running)
    goto = k.rt.go_to([0.0, 0.0, 1.0], "map")
    assert np.allclose(k.rt.tracker.target[0], [1.0, 2.0, 1.0])
    k.fly(30.0, until=lambda: not goto.running)
    assert np.allclose(k.rt.from_odom(k.here, "map"), [0.0, 0.0, 1.0], atol=0.15)


def test_land_descends_then_hands_over_to_the_controller_and_succeeds_at_touchdown():
    k = Kinematic()
    k.rt.takeoff(1.0)
    k.fly(20.0, until=lambda: not k.rt.operation.running)
    land = k.rt.land(0.5)
    assert land.running and not k.rt.requests
    k.fly(20.0, until=lambda: bool(k.rt.requests))
    assert k.rt.requests == ["land"] and k.here[2] < 0.1
    assert not k.rt.cancel(land)                          # the controller lands it now
    k.rt.controller_mode("landing")
    assert land.running
    k.rt.controller_mode("disarmed")
    assert land.status == SUCCEEDED and land.touchdown_altitude == pytest.approx(k.here[2])
    now = Kinematic()
    assert now.rt.land(0.0).running and now.rt.requests == ["land"]   # 0: the controller's descent at once


def test_an_operation_ends_when_the_controller_stops_flying_it():
    k = Kinematic()
    op = k.rt.takeoff(1.0)
    k.rt.controller_mode("failsafe")
    assert op.status == ABORTED and op.message == "the controller is failsafe now"
    assert "not armed" in k.rt.takeoff(1.0).message or "lands" in k.rt.takeoff(1.0).message


def test_the_mission_parameter_is_an_operation_begun_at_arming():
    values = validate(TRACKER_SCHEMA, {"mission": "hover", "hold_time": 0.5})
    rt = TrackerRuntime(values, 9.81)
    rt.controller_mode("armed")
    rt.odometry(0.01, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert rt.operation.kind == "mission" and rt.operation.ids == ["hover"] and rt.operation.running


def test_an_operation_right_after_arming_starts_before_the_next_odometry_sample():
    rt = TrackerRuntime(validate(TRACKER_NODE_SCHEMA, {"mission": "none"}), 9.81)
    rt.odometry(0.01, [[0.5, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    rt.controller_mode("armed")                           # no sample since: no mission yet
    op = rt.takeoff(1.0)
    assert op.running, op.message
    assert np.allclose(rt.tracker.target[0], [0.5, 0.0, 1.0]) and rt.missions_started == 1


def test_a_takeoff_before_the_arming_waits_for_it_then_climbs_or_is_refused_at_the_wait_s_end():
    from quad_smc.mission.operations import ARM_WAIT_S
    rt = TrackerRuntime(validate(TRACKER_NODE_SCHEMA, {"mission": "none", "hold_time": 0.5}), 9.81)
    rt.controller_mode("disarmed")
    rt.odometry(0.01, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    op = rt.takeoff(1.0)
    assert op.running and op.waits is not None and rt.tracker is None
    rt.odometry(0.02, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    rt.controller_mode("armed")                           # an arm and a takeoff sent together: no race
    rt.odometry(0.03, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert op.running and op.waits is None and np.allclose(rt.tracker.target[0], [0.0, 0.0, 1.0])

    late = TrackerRuntime(validate(TRACKER_NODE_SCHEMA, {"mission": "none"}), 9.81)
    late.odometry(0.01, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    op = late.takeoff(1.0)
    late.odometry(0.01 + ARM_WAIT_S - 0.01, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert op.running
    late.odometry(0.02 + ARM_WAIT_S, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert op.status == ABORTED and op.message == ("refused: the controller did not arm within 10 s "
                                                   "(mode unknown)"), op.message
    waiting = late.takeoff(1.0)
    assert late.cancel(waiting) and waiting.status == CANCELED

    early = TrackerRuntime(validate(TRACKER_NODE_SCHEMA, {"mission": "none"}), 9.81)
    op = early.takeoff(1.0)                               # before any odometry: a stack still starting
    assert op.running and op.waits[2] is None, op.message
    early.odometry(5.0, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    early.odometry(5.0 + ARM_WAIT_S - 0.01, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert op.running                                     # the wait counts from the first sample
    early.odometry(5.01 + ARM_WAIT_S, [[0.0, 0.0, 0.0]], LEVEL, [[0.0] * 3])
    assert op.status == ABORTED and "did not arm within 10 s" in op.message


def test_a_path_file_is_read_with_its_defaults_and_refused_naming_the_line(tmp_path):
    from quad_smc.mission.paths import read_path_file
    from quad_sim.config import ConfigError
    shipped = read_path_file(Path(__file__).resolve().parents[1] / "config" / "paths" / "abcd.yaml")
    assert shipped.ids == list(PATH) and shipped.points == [list(v) for v in PATH.values()]
    (tmp_path / "p.yaml").write_text("poses:\n  - {x: 1, y: 2, z: 1}\n  - {x: 0, y: 0, z: 1}\n")
    plain = read_path_file(tmp_path / "p.yaml")
    assert (plain.frame, plain.speed, plain.ids) == ("odom", 0.0, ["1", "2"])
    for text, message in (("speed: 50\nposes: [{x: 0, y: 0, z: 1}]\n", ":1: speed 50 m/s: expected 0"),
                          ("poses: []\n", ":1: 'poses': expected a non-empty list"),
                          ("poses:\n  - {x: 0, y: 0}\n", ":2: pose 1: missing 'z' [m]"),
                          ("poses:\n  - {x: 0, y: 0, z: .nan}\n", ":2: pose 1: expected finite x, y, z"),
                          ("poses:\n  - {id: A, x: 0, y: 0, z: 1}\n  - {id: A, x: 1, y: 0, z: 1}\n",
                           ":2: 'poses': ids must differ"),
                          ("frame: [odom]\nposes: [{x: 0, y: 0, z: 1}]\n", ":1: 'frame': expected a non-empty name"),
                          ("speeds: 1\n", ":1: unknown key 'speeds'")):
        (tmp_path / "bad.yaml").write_text(text)
        with pytest.raises(ConfigError) as err:
            read_path_file(tmp_path / "bad.yaml")
        assert f"bad.yaml{message}" in str(err.value), (text, str(err.value))
