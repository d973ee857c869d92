"""`quad-smc fly --fleet`: a fleet's stack over ROS, against the offline fleet, to the last bit."""
from pathlib import Path

import numpy as np
import pytest
from ros_harness import same_table

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.flight
def test_the_pair_flies_its_waypoints_over_ros_as_offline_byte_for_byte(tmp_path):
    """The acceptance flight: the paper's two quadrotors, each through A-D from its own start, one container,
    lockstep over both vehicles' components; every step of both the offline fleet's."""
    differ, s, _, offline = same_table(tmp_path, (), "--fleet", str(ROOT / "config/fleets/pair.yaml"), "--mission",
                                       "waypoints", "--duration", "40")
    assert not differ, differ
    assert s["code"] == 0 and s["ok"] and s["landed"], s
    assert [v["name"] for v in s["vehicles"]] == ["large", "small"] == [v["name"] for v in offline["vehicles"]]
    for v in s["vehicles"]:
        assert v["ok"] and v["controller"] == "smc_oc" and v["mission"] == "waypoints", v
        assert [w["name"] for w in v["waypoints"]] == ["A", "B", "C", "D"] and all(w["reached"] for w in v["waypoints"])
        assert abs(v["roll_mean_deg"]) <= 0.05 and abs(v["pitch_mean_deg"]) <= 0.05, v
        assert v["armed_at_s"] == 0.5 and v["final_altitude_m"] <= 0.05, v
    assert abs(s["vehicles"][1]["final_position_m"][0] - 3.0) < 0.1            # its path, from its own start
    assert s["closest_pair"] == ["large", "small"] and s["closest_approach_m"] > s["min_separation_m"], s
    assert not s["separation_breach"] and s["cpu_s"].keys() == {"stack"}, s   # one process by default


@pytest.mark.flight
def test_a_separation_breach_over_ros_holds_every_tracker_and_fails_naming_the_pair(tmp_path):
    """A gust blows the small quadrotor towards the large one: the fleet's simulator names the pair, every
    tracker holds from the step after (the notice awaited in lockstep), and the flight fails; the table is the
    offline fleet's, whose trackers hold at the same step (test_fleet.py)."""
    fleet = tmp_path / "gust.yaml"
    fleet.write_text("fleet:\n  min_separation: 1.0\n  vehicles:\n"
                     "    - {name: a, vehicle: large, start: [0, 0, 0], mission: hover}\n"
                     "    - {name: b, vehicle: small, start: [2.2, 0, 0], mission: hover,\n"
                     "       faults: ['gust start=7 duration=2 fx=-2.5']}\n")
    differ, s, _, offline = same_table(tmp_path, ("--processes", "separate"), "--fleet", str(fleet), "--duration",
                                       "12")
    assert not differ, differ
    assert s["code"] == 1 and not s["ok"], s
    assert s["failure"].startswith("separation breached: a and b within") and "min_separation 1 m" in s["failure"]
    assert offline["failure"].startswith("separation breached: a and b came within"), offline
    assert 7.0 < float(s["separation_breach"].split(" at ")[1].split()[0]) < 9.5, s
    logs = "".join(p.read_text() for p in Path(s["logs"]).glob("*.log"))
    for name in ("a", "b"):
        assert f"[{name}.position_tracker]: holding: separation: a and b within" in logs, logs[-3000:]


@pytest.mark.graph
def test_every_vehicle_has_its_topics_its_frames_on_tf_and_the_fleet_its_closest_pair_on_diagnostics(tmp_path):
    """The pair on the wall clock (so that a probe sees it fly): each vehicle's odometry below its name, /tf
    with odom -> <name>/base_link at the odometry's pose, /tf_static each vehicle's sonar, one /clock, and the
    fleet's simulator reporting the closest pair."""
    import json
    import signal
    import subprocess
    import sys

    from conftest import tf2_msgs
    from ros_harness import next_domain, probe
    tf2_msgs()
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from tf2_msgs.msg import TFMessage

    domain = next_domain()
    with probe(domain) as p:
        tf, static, odom, diag, clock = [], [], {"large": [], "small": []}, [], []
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        p.node.create_subscription(TFMessage, "/tf", lambda m: tf.extend(m.transforms), 1000)
        p.node.create_subscription(TFMessage, "/tf_static", lambda m: static.extend(m.transforms),
                                   QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        for name, samples in odom.items():
            p.node.create_subscription(Odometry, f"/{name}/odom", lambda m, s=samples: s.append(m), reliable)
        p.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.extend(
            {v.key: v.value for v in s.values} for s in m.status if s.name == "/simulator"), 50)
        p.node.create_subscription(Clock, "/clock", lambda m: clock.append(m), 10)
        proc = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "fly", "--fleet", "pair", "--real-time",
                                 "--duration", "15", "--json", "--domain", str(domain)], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert p.spin_until(lambda: all(len(s) > 300 for s in odom.values()) and len(diag) > 3
                                and static, 120.0)
            out, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.communicate(timeout=30)
    s = json.loads(out.strip().splitlines()[-1])
    assert s["ok"] is not None and [v["name"] for v in s["vehicles"]] == ["large", "small"], err[-2000:]
    assert {(t.header.frame_id, t.child_frame_id) for t in tf} == {("odom", "large/base_link"),
                                                                 ("odom", "small/base_link")}
    assert {(t.header.frame_id, t.child_frame_id) for t in static} == {("large/base_link", "large/sonar_link"),
                                                                     ("small/base_link", "small/sonar_link")}
    # Each flies the same path from its own start, 3 m apart (the probe may join mid-flight: compared at the
    # same stamps). On the wall clock each vehicle's samples are late by what its host gives it, so the two
    # fly apart a little: with both CPUs saturated (a second CI run beside this one) the median was 0.16-0.17 m
    # off. What is checked is the start each odometry counts from (a shared one gives 0 m), not the tracking.
    x = {name: {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose.pose.position.x for m in samples}
         for name, samples in odom.items()}
    apart = [x["small"][k] - x["large"][k] for k in x["large"].keys() & x["small"].keys()]
    assert len(apart) > 200 and abs(np.median(apart) - 3.0) < 0.5, np.median(apart)
    for name in ("large", "small"):
        assert {m.header.frame_id for m in odom[name]} == {"odom"}
        assert {m.child_frame_id for m in odom[name]} == {f"{name}/base_link"}
        pose = {(t.header.stamp.sec, t.header.stamp.nanosec): t.transform.translation for t in tf
                if t.child_frame_id == f"{name}/base_link"}
        matched = [(pose[k], m.pose.pose.position) for m in odom[name]
                   if (k := (m.header.stamp.sec, m.header.stamp.nanosec)) in pose]
        assert len(matched) > 200 and all((a.x, a.y, a.z) == (b.x, b.y, b.z) for a, b in matched)
    last = diag[-1]
    assert last["vehicles"] == "large small" and last["closest_pair"] == "large and small", last
    assert 2.5 < float(last["closest_approach_m"]) < 3.5 and last["separation_breach"] == "", last


@pytest.mark.flight
def test_a_fleet_recorded_with_its_markers_is_analysed_per_vehicle(tmp_path):
    """`fly --fleet --record --visualize`: one bag of every vehicle's topics, a visualizer per vehicle, the
    fleet's layouts written; `analyze` reads the bag a vehicle at a time, as each flew."""
    import json
    import subprocess
    import sys

    from ros_harness import fly
    bag = tmp_path / "bag"
    code, s = fly("--fleet", "pair", "--mission", "hover", "--duration", "12", "--record", str(bag), "--visualize")
    assert code == 0 and s["ok"] and s["landed"], s
    assert [Path(p).name for p in s["layouts"]] == ["pair.rviz", "pair_layout.json"]
    assert all(Path(p).is_file() for p in s["layouts"])
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "analyze", str(bag), "--json"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert [v["name"] for v in doc["vehicles"]] == ["large", "small"], doc
    for v, flown in zip(doc["vehicles"], s["vehicles"]):
        assert v["steady_samples"] > 500 and abs(v["roll_mean_deg"] - flown["roll_mean_deg"]) < 0.05, (v, flown)
    from quad_smc.bags.flights import open_bag
    reader = open_bag(bag)
    try:
        counts = {c.topic: c.msgcount for c in reader.connections}
    finally:
        reader.close()
    for name in ("large", "small"):
        assert counts.get(f"/{name}/visualization", 0) > 10 and counts.get(f"/{name}/odom", 0) > 1000, counts
