"""The live view: what the visualizer draws (quad_smc.plots.scene) and the markers a flight publishes."""
import json
import subprocess
import sys

import numpy as np
import pytest
from ros_harness import ROOT, next_domain, probe

from quad_sim.vehicle import load_vehicle
from quad_smc.plots.scene import IDLE_GREY, Scene, rotor_colours, thrust_shares


@pytest.mark.unit
def test_a_rotor_commanded_faster_is_drawn_brighter():
    k = np.full(4, 1e-5)
    colours = rotor_colours([400.0, 420.0, 380.0, 400.0], k)
    brightness = [c[0] for c in colours]
    assert brightness[1] > brightness[0] == brightness[3] > brightness[2]
    assert rotor_colours([400.0] * 4, k)[0][0] == pytest.approx(0.5)        # a quarter each: half bright
    assert rotor_colours([0.0] * 4, k) == [IDLE_GREY] * 4                    # nothing commanded
    # The share of thrust, not of speed: k w^2, so a rotor with more lift at the same speed is brighter.
    shares = thrust_shares([400.0] * 4, [1.1e-5, 1e-5, 1e-5, 1e-5])
    assert shares[0] > shares[1] and shares.sum() == pytest.approx(1.0)


@pytest.mark.unit
def test_the_scene_places_the_rotors_at_the_pose_and_keeps_the_path():
    v = load_vehicle("large")
    scene = Scene(v, {"A": (1.5, 0.0, 1.0), "B": (1.5, 1.5, 1.0)}, path_points=3, path_spacing=0.01)
    assert {(s.ns, s.id) for s in scene.shapes()} == {("waypoints", 0), ("waypoint_names", 0),
                                                     ("waypoint_names", 1)}   # no pose yet: no vehicle
    yaw90 = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))
    for x in (0.0, 0.005, 0.1, 0.2, 0.3):
        scene.odometry((x, 0.0, 1.0), yaw90)
    scene.command([400.0, 410.0, 400.0, 390.0])
    scene.setpoint_at((0.3, 0.0, 1.0))
    shapes = {(s.ns, s.id): s for s in scene.shapes()}
    assert {("body", 0), ("arms", 0), ("rotors", 3), ("setpoint", 0), ("path", 0)} <= set(shapes)
    # Path: a point per path_spacing (0.005 m was too close), the oldest dropped beyond path_points.
    assert [p[0] for p in shapes[("path", 0)].points] == [0.1, 0.2, 0.3]
    # Rotor i's hub: the pose's position plus the rotated arm (yaw 90 deg turns body +x into odom +y).
    for i, r in enumerate(v.positions):
        hub = np.array(shapes[("rotors", i)].position)
        np.testing.assert_allclose(hub, [0.3 - r[1], r[0], 1.0], atol=1e-12)
    assert shapes[("rotors", 1)].color[0] > shapes[("rotors", 0)].color[0] > shapes[("rotors", 3)].color[0]


@pytest.mark.flight
def test_a_flight_publishes_markers_in_odom_with_rotor_colours_following_the_commands():
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    from quad_smc.ros.messages import stamp_ns
    domain = next_domain()
    arrays, commands = [], []
    with probe(domain) as p:
        p.node.create_subscription(MarkerArray, "/quad/visualization", arrays.append, 100)
        p.node.create_subscription(JointState, "/quad/command/motor_speed",
                                   lambda m: commands.append((stamp_ns(m.header.stamp), list(m.velocity))), 1000)
        # In real time, as the live view is watched: the visualizer draws at a wall-clock rate, and a lockstep
        # flight in one process runs at 9-11 x, too fast for enough markers inside the window judged below.
        fly = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "fly", "--json", "--domain", str(domain),
                                "--mission", "waypoints", "--duration", "12", "--visualize", "--real-time"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            while fly.poll() is None:
                p.executor.spin_once(timeout_sec=0.05)
            out, err = fly.communicate(timeout=60)
        finally:
            if fly.poll() is None:
                fly.terminate()
                fly.wait(timeout=30)
    summary = json.loads(out.strip().splitlines()[-1])
    # 12 s reach A and B, not all four: the flight flew, nothing else failed, the visualizer did not exit.
    assert summary["failure"] == "not every waypoint was reached" and "visualizer" not in summary, \
        (summary, err[-2000:])
    assert [w["name"] for w in summary["waypoints"] if w["reached"]][:1] == ["A"], summary["waypoints"]
    assert len(arrays) > 20, (len(arrays), err[-2000:])
    names = {(m.ns, m.id) for m in arrays[-1].markers}
    assert names == {("body", 0), ("arms", 0), *(("rotors", i) for i in range(4)), ("setpoint", 0), ("path", 0),
                     ("waypoints", 0), *(("waypoint_names", i) for i in range(4))}, names
    assert {m.header.frame_id for a in arrays for m in a.markers} == {"odom"}
    assert [m.text for m in arrays[-1].markers if m.ns == "waypoint_names"] == ["A", "B", "C", "D"]
    # Flying (the 6 s before the landing's last second, the motors then stop): each rotor's mean brightness
    # is twice its mean share of the commanded thrust (k w^2, k alike on the shipped vehicle), and the rotors
    # rank the same in both.
    end = max(t for t, v in commands if max(v) > 0) - 1e9
    flying = [a for a in arrays if end - 6e9 <= stamp_ns(a.markers[0].header.stamp) <= end]
    bright = np.mean([[m.color.r for m in sorted((m for m in a.markers if m.ns == "rotors"), key=lambda m: m.id)]
                      for a in flying], axis=0)
    speeds = np.array([v for t, v in commands if end - 6e9 <= t <= end])
    assert len(flying) > 5 and len(speeds) > 100, (len(flying), len(speeds))
    shares = np.mean(speeds ** 2 / (speeds ** 2).sum(axis=1, keepdims=True), axis=0)
    np.testing.assert_allclose(bright, 2 * shares, atol=0.005)
    # Rotors commanded apart (shares 0.002 or more apart: the nonidentical rotors) rank alike.
    apart = [(i, j) for i in range(4) for j in range(4) if shares[i] - shares[j] > 0.002]
    assert apart and all(bright[i] > bright[j] for i, j in apart), (bright, shares)


def _documented_topics() -> set[str]:
    from test_package import tables
    text = (ROOT / "docs/interfaces.md").read_text()
    rows = next(rows for _, rows in tables(text) if rows[0][:3] == ["topic", "type", "publisher"])
    return {n if n.startswith("/") else f"/quad/{n}" for n in (r[0].strip("`") for r in rows[2:])}


def foxglove_topics(layout: dict) -> set[str]:
    """The topics a Foxglove layout opens, every panel of it placed in its tree (asserted)."""
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])     # every panel placed, none missing
    used = set(layout["configById"]["3D!quadsmc"]["topics"])
    for panel in layout["configById"].values():
        paths = [p["value"] for p in panel.get("paths", [])] + ([panel["path"]] if "path" in panel else [])
        used |= {p.split(".")[0] for p in paths}
    return used


@pytest.mark.unit
def test_the_foxglove_layout_and_the_rviz_config_open_documented_topics():
    import yaml
    topics = _documented_topics()
    used = foxglove_topics(json.loads((ROOT / "config/foxglove/quad_smc_layout.json").read_text()))
    assert {"/quad/visualization", "/quad/visualization/attitude_error", "/quad/mode"} <= used
    assert used <= topics, used - topics
    rviz = yaml.safe_load((ROOT / "config/rviz/quad_smc.rviz").read_text())["Visualization Manager"]
    assert rviz["Global Options"]["Fixed Frame"] == "odom"
    shown = {d["Topic"]["Value"] for d in rviz["Displays"] if "Topic" in d}
    assert "/quad/visualization" in shown and shown <= topics, shown - topics
