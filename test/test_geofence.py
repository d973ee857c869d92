"""Run-time inputs checked like files are: goal frames and altitude limits, and a geofence (offline and over ROS)."""
import math

import numpy as np
import pytest
from ros_harness import CONFIG, graph, probe, same_table, standard_stack, start_simulator

from quad_sim.config import ConfigError, read_param_file, validate
from quad_sim.faults import parse_fault
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.safety import SAFETY_SCHEMA, Supervisor
from quad_smc.mission.geofence import Geofence
from quad_smc.mission.tracker import TRACKER_SCHEMA, check_waypoints
from quad_smc.offline.simulation import Scenario, run

LEVEL = (1.0, 0.0, 0.0, 0.0)
BAD_GOALS = {   # what RViz's "2D Goal Pose" sends, and the other ways a goal can be wrong
    "frame_id 'map' is not the odometry frame": ((0.5, 0.0, 1.0), LEVEL, "map"),
    "below min_altitude": ((0.5, 0.0, 0.0), LEVEL, "odom"),
    "above max_altitude": ((0.5, 0.0, 3.6), LEVEL, "odom"),
    "outside the geofence": ((12.0, 0.0, 1.0), LEVEL, "odom"),
    "not finite": ((math.nan, 0.0, 1.0), LEVEL, "odom"),
    "not a unit quaternion": ((0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), "odom"),
}
ARM_AT = 0.5      # the ROS flights arm after the IMU sample at this simulated time (the controller's arm_at)
GUST_OUT = "gust start=10 duration=1.5 fx=8"     # 8 N for 1.5 s: beyond what a 15 deg tilt holds on 1.5 kg


def tracker_params(**changes):
    pf = read_param_file(CONFIG / "tracker.yaml", ["position_tracker"])
    return {**validate(TRACKER_SCHEMA, pf.values, pf.where, allow_unknown=True), **changes}


@pytest.mark.unit
@pytest.mark.parametrize("why", BAD_GOALS)
def test_each_bad_goal_is_refused_with_its_reason(why):
    position, orientation, frame = BAD_GOALS[why]
    assert why in Geofence().goal_refusal(position, orientation, frame, "odom")


@pytest.mark.unit
def test_a_good_goal_passes_and_the_limits_follow_the_parameters():
    fence = Geofence()
    assert fence.goal_refusal((0.5, 0.0, 1.2), LEVEL, "odom", "odom") == ""
    assert fence.goal_refusal((0.5, 0.0, 1.2), LEVEL, "quad1/odom", "quad1/odom") == ""
    small = {"fence.radius": 0.4, "fence.return_margin": 0.1}
    assert "outside the geofence" in Geofence(small).goal_refusal((0.5, 0.0, 1.2))
    assert Geofence({**small, "fence.enabled": False}).goal_refusal((0.5, 0.0, 1.2)) == ""
    with pytest.raises(ConfigError, match="return_margin"):
        Geofence({"fence.radius": 0.4})
    with pytest.raises(ConfigError, match="min_altitude"):
        Geofence({"min_altitude": 2.0, "max_altitude": 1.0})
    with pytest.raises(ConfigError, match="fence.max_altitude"):
        Geofence({"max_altitude": 5.0})


@pytest.mark.unit
def test_the_verdicts_of_a_batch_are_each_row_s_breach():
    """Geofence.breaches (the tracker's per sample) says what breach says of each row: inside, beyond the
    radius, above the ceiling, on the edge, NaN; and nothing when the fence is off."""
    fence = Geofence({"fence.radius": 5.0, "fence.max_altitude": 3.0, "max_altitude": 3.0})
    rows = [(0.0, 0.0, 1.0), (6.0, 0.0, 1.0), (3.0, 4.0, 1.0), (0.0, 0.0, 3.5), (math.nan, 0.0, 1.0),
            (3.0, 4.0, 3.0), (-4.0, -3.5, 2.0)]
    verdicts = fence.breaches(np.array(rows))
    assert verdicts == [fence.breach(r) for r in rows]
    assert [bool(v) for v in verdicts] == [False, True, False, True, False, False, True]
    off = Geofence({"fence.enabled": False})
    assert off.breaches(np.array(rows)) == [""] * len(rows)


@pytest.mark.unit
def test_waypoints_outside_the_limits_are_refused_at_load():
    check_waypoints(tracker_params(mission="waypoints"))          # the shipped missions fit the defaults
    check_waypoints(tracker_params(mission="hover"))
    with pytest.raises(ValueError, match="waypoint B .* outside the geofence"):
        check_waypoints(tracker_params(mission="waypoints", **{"fence.radius": 1.6}))
    with pytest.raises(ValueError, match="hover_position .* below min_altitude"):
        check_waypoints(tracker_params(hover_position=[0.0, 0.0, 0.1]))


@pytest.mark.unit
def test_the_fence_failsafe_holds_the_altitude_until_back_inside():
    sup = Supervisor(validate(SAFETY_SCHEMA, {}))
    sup.arm()
    assert sup.check_fence(10.0, 1.0, "geofence: out") and sup.mode == "failsafe" and sup.steered
    steer = np.array([[0.1, -0.05, 0.0, 1.0]])
    assert sup.check_fence(12.0, 1.0, "geofence: still out") is False
    assert sup.reference(12.0, steer, 0.0).tolist() == [[0.1, -0.05, 0.0, 1.0]]       # steered, altitude held
    sup.check_fence(13.0, 1.0, "")                                                     # back inside
    assert sup.reference(14.0, steer, 0.0)[0, 3] == pytest.approx(1.0 - sup.p["descent_rate"] * 1.0)


def offline_gust_flight():
    v = load_vehicle("large")
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   duration=30.0, tracker=tracker_params(mission="hover"), fence={"fence.radius": 1.0},
                   faults=(parse_fault(GUST_OUT),))
    return run(scn, record=True)


@pytest.mark.unit
def test_offline_a_gust_out_of_the_fence_ends_in_a_landing_inside():
    out = offline_gust_flight()
    sup = out.supervisors[0]
    assert sup.mode == "disarmed" and sup.reason.startswith("landed after failsafe: geofence"), sup.reason
    pos = out.trace.position[:, 0]
    assert np.hypot(pos[:, 0], pos[:, 1]).max() > 2.0                   # the gust took it well outside
    assert np.hypot(*pos[-1, :2]) < 1.0 and pos[-1, 2] < 0.05           # landed inside


@pytest.mark.flight
def test_over_ros_bad_goals_are_refused_and_the_vehicle_keeps_its_hover(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry

    seen = {"pos": [], "trk": {}}
    with graph(tmp_path) as g:
        standard_stack(g, ctl={"arm_at": ARM_AT}, trk={"mission": "hover"}, simulator=False)
        with probe(g.domain) as p:
            p.node.create_subscription(Odometry, "/quad/odom", lambda m: seen["pos"].append(
                (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position)), 50)

            def on_diag(m):
                for s in m.status:
                    if s.name.endswith("position_tracker"):
                        seen["trk"] = {v.key: v.value for v in s.values}
            p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
            setpoints = p.node.create_subscription(PoseStamped, "/quad/setpoint", lambda m: seen.__setitem__(
                "setpoint", (m.pose.position.x, m.pose.position.y, m.pose.position.z)), 50)
            # Matched with the tracker before time starts: in lockstep 10 s may fly in half a second.
            assert p.spin_until(lambda: setpoints.get_publisher_count() > 0, 60.0)
            start_simulator(g, {"wait_for_subscribers": ["imu/data", "odom:2"]})    # this probe listens too
            assert p.spin_until(lambda: seen["pos"], 60.0), g.log("simulator")
            armed_at = ARM_AT
            pub = p.node.create_publisher(PoseStamped, "/quad/goal", 10)
            assert p.spin_until(lambda: seen["pos"][-1][0] > armed_at + 10.0, 120.0), g.log("simulator")
            before = seen["pos"][-1][1]
            target = seen["setpoint"]
            assert target == pytest.approx((0.0, 0.0, 1.0), abs=1e-9) and abs(before.z - 1.0) < 0.05, target
            p.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
            for position, orientation, frame in BAD_GOALS.values():
                msg = PoseStamped()
                msg.header.frame_id = frame
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
                o = msg.pose.orientation
                o.w, o.x, o.y, o.z = orientation
                pub.publish(msg)
            t_sent = seen["pos"][-1][0]
            assert p.spin_until(lambda: seen["trk"].get("goals_refused") == str(len(BAD_GOALS)) and
                                seen["pos"][-1][0] > t_sent + 3.0, 60.0), (seen["trk"], g.log("position_tracker"))
            after = seen["pos"][-1][1]
    # Refused goals leave the tracker's reference point exactly where it was, and the vehicle holds it
    # (within acceptance_radius: the hover's own wander, which a loaded host's setpoint lag changes).
    assert seen["setpoint"] == target, seen["setpoint"]
    assert math.dist(target, (after.x, after.y, after.z)) < 0.15, after
    log = g.log("position_tracker")
    assert all(f"goal refused: {why}" in log or why in log for why in BAD_GOALS), log


@pytest.mark.flight
def test_over_ros_a_gust_out_of_the_fence_fails_safe_and_lands_inside(tmp_path):
    """The tracker's verdict reaches the controller on `fence`, in the step the offline run takes it in: the
    ROS flight (one process) is the offline one to the last bit, the breach, the return and the landing."""
    from quad_smc.offline.timeseries import read
    differ, s, table, offline = same_table(tmp_path, (), "--mission", "hover", "--duration", "24", "--fault",
                                           GUST_OUT, "--param", "position_tracker:fence.radius=1.0")
    assert not differ, differ
    assert offline["controller_state"]["reason"].startswith("landed after failsafe: geofence"), offline
    assert s["stack"]["controller_reason"] == offline["controller_state"]["reason"], s["stack"]
    t = read(table)
    far = np.hypot(t["x_m"], t["y_m"])
    assert far.max() > 2.0 and far[-1] < 1.0 and t["z_m"][-1] < 0.05, (far.max(), far[-1], t["z_m"][-1])
