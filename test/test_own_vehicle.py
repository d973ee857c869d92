"""A vehicle of a user's own (a name the package does not ship, an x frame, its own mass and inertias) and a
gains file of their own, outside the package, flown by every entry point: it hovers at 1 m with smc_oc."""
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from ros_harness import CONFIG, ROOT, arming_of, graph, next_domain, probe

VEHICLE = {"vehicle": {
    "name": "tester", "mass": 0.9, "inertia": [0.008, 0.009, 0.015], "gravity": 9.81, "frame": "x",
    "arm_length": 0.17, "spin": [1, -1, 1, -1], "rotor_inertia": 3.0e-5, "motor_time_constant": 0.025,
    "rotor_speed_min": 90.0, "rotor_speed_max": 900.0, "motor_power_max": 80.0, "body_drag": [0.0, 0.0, 0.0],
    "h_force": 0.0, "nominal": {"k": 8.0e-6, "alpha": 1.3e-7},
    "rotor_sets": {"identical": {"k": [8.0e-6] * 4, "alpha": [1.3e-7] * 4},
                   "nonidentical": {"k": [8.2e-6, 7.8e-6, 8.1e-6, 7.85e-6],
                                    "alpha": [1.33e-7, 1.27e-7, 1.31e-7, 1.28e-7]}}}}


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """my_vehicle.yaml and my_gains.yaml in a folder of the user's: the gains, the shipped defaults with a
    gentler altitude loop (a file of one's own, not a copy)."""
    folder = tmp_path_factory.mktemp("mine")
    vehicle = folder / "my_vehicle.yaml"
    vehicle.write_text(yaml.safe_dump({"/**": {"ros__parameters": VEHICLE}}))
    gains = yaml.safe_load((CONFIG / "controllers" / "default.yaml").read_text())
    params = next(iter(gains.values()))["ros__parameters"]
    params["gains"]["smc"]["lambda"] = [4.0, 4.0, 2.0, 1.5]
    (folder / "my_gains.yaml").write_text(yaml.safe_dump({"/**/attitude_controller": {"ros__parameters": params}}))
    return folder, vehicle, folder / "my_gains.yaml"


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.mark.unit
def test_quad_smc_vehicle_reports_what_a_builder_wants_to_know(own):
    _, vehicle, gains = own
    out = cli("vehicle", vehicle, "--gains", gains, "--json")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    hover = r["rotor_sets"]["nominal"]
    assert hover["hover_speed_rad_s"] == pytest.approx([np.sqrt(0.9 * 9.81 / (4 * 8e-6))] * 4)
    assert hover["thrust_to_weight"] == pytest.approx(4 * 8e-6 * 900 ** 2 / (0.9 * 9.81))
    assert hover["hover_power_w"] == pytest.approx(4 * 1.3e-7 * np.sqrt(0.9 * 9.81 / 32e-6) ** 3)
    assert r["authority_at_hover"]["roll"]["torque_nm"] > 0
    off = r["offsets"]["nonidentical"]
    smc, oc = off["smc"], off["smc_oc"]
    assert max(abs(smc["roll_mean_deg"]), abs(smc["pitch_mean_deg"])) > 0.3, off       # the offset, and its cure
    assert max(abs(oc["roll_mean_deg"]), abs(oc["pitch_mean_deg"])) < 0.05, off
    bad = cli("vehicle", own[0] / "missing.yaml")
    assert bad.returncode == 2 and "missing.yaml" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.unit
def test_compare_and_identify_take_the_own_vehicle_and_gains(own, tmp_path):
    _, vehicle, gains = own
    out = cli("compare", "controllers", "--vehicle", vehicle, "--gains", gains, "--json")
    assert out.returncode == 0, out.stderr
    rows = {r["controller"]: r for r in json.loads(out.stdout)["results"]}
    oc = rows["smc_oc"]
    assert oc["stable"] and abs(oc["roll_mean_deg"]) < 0.05 and abs(oc["alt_mean_m"]) < 0.01, oc
    # The thrust stand, identification, and the conventional SMC flown on the identified model: level.
    assert cli("stand", "--vehicle", vehicle, "-o", tmp_path / "stand.csv").returncode == 0
    ident = cli("identify", tmp_path / "stand.csv", "-o", tmp_path / "rotors.yaml")
    assert ident.returncode == 0, ident.stderr
    out = cli("compare", "controllers", "--vehicle", vehicle, "--gains", gains, "--model", tmp_path / "rotors.yaml",
              "--json")
    smc = next(r for r in json.loads(out.stdout)["results"] if r["controller"] == "smc")
    assert abs(smc["roll_mean_deg"]) < 0.1 and abs(smc["pitch_mean_deg"]) < 0.1, smc


@pytest.mark.flight
def test_fly_hovers_the_own_vehicle_at_one_metre(own):
    _, vehicle, gains = own
    out = cli("fly", "--vehicle", vehicle, "--gains", gains, "--duration", "12", "--json", "--domain", next_domain())
    s = json.loads(out.stdout)
    assert out.returncode == 0 and s["ok"] and s["landed"], s
    assert abs(s["alt_mean_m"]) < 0.02 and abs(s["roll_mean_deg"]) < 0.1 and abs(s["pitch_mean_deg"]) < 0.1, s


@pytest.mark.flight
def test_the_nodes_started_by_hand_hover_the_own_vehicle_at_one_metre(own, tmp_path):
    """As the README starts them: `attitude_controller --ros-args --params-file my_gains.yaml -p vehicle:=PATH`."""
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    _, vehicle, gains = own

    def node(name, *files, extra=()):
        cmd = [sys.executable, "-m", f"quad_smc.nodes.{name}", "--ros-args", "-r", "__ns:=/quad"]
        for f in files:
            cmd += ["--params-file", str(f)]
        return cmd + ["-p", f"vehicle:={vehicle}", *extra]

    with graph(tmp_path) as g:
        with probe(g.domain) as p:
            z, armed = [], arming_of(p.node)
            # Reliable and deep: in lockstep odometry comes several times faster than real time, and a
            # best-effort reader starved of CPU beside three busy nodes lost nearly all of it (seen once).
            p.node.create_subscription(Odometry, "/quad/odom", lambda m: z.append(
                (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.z)),
                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            g.start("simulator", node("simulator", CONFIG / "simulator.yaml"))
            g.start("attitude_controller", node("attitude_controller", gains, extra=("-p", "use_sim_time:=true")))
            g.start("position_tracker", [sys.executable, "-m", "quad_smc.nodes.position_tracker", "--ros-args",
                                         "-r", "__ns:=/quad", "--params-file", str(CONFIG / "tracker.yaml"),
                                         "-p", "use_sim_time:=true"])
            p.arm("/quad/arm")
            # When it armed, on the simulated clock: the controller says (the service's answer comes at a
            # wall-clock moment, while the flight runs on in lockstep several times faster than real time).
            assert p.spin_until(lambda: armed, 60.0), g.log("attitude_controller")
            armed_at = armed[0]
            # Until 50 samples of the steady window came: in lockstep many times faster than real time a probe
            # that lags loses samples from the simulator's history (depth 100), and the flight flies on.
            assert p.spin_until(lambda: sum(t > armed_at + 7.0 for t, _ in z) > 50, 180.0), \
                (z[-1:], g.log("attitude_controller"))
    late = np.array([h for t, h in z if t > armed_at + 7.0])
    assert len(late) > 50 and abs(late.mean() - 1.0) < 0.03, late.mean()
