"""Fleets: a plant batch of mixed vehicles, a noise stream per vehicle, fleet files, a fleet flown offline."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quad_sim.config import ConfigError
from quad_sim.dynamics import Plant
from quad_sim.sensors import SensorConfig, Sensors
from quad_sim.vehicle import load_vehicle
from quad_smc.offline.fleet import SeparationWatch, fly_fleet
from quad_smc.stack.fleet import load_fleet, noise_seed

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[1]


def test_a_mixed_batch_flies_each_row_as_its_vehicle_alone_bit_for_bit():
    large, small = load_vehicle("large"), load_vehicle("small")
    rows = [large, small, large]
    truths = [v.rotor_set("nonidentical") for v in rows]
    batch = Plant(rows, k=np.array([t.k for t in truths]), alpha=np.array([t.alpha for t in truths]))
    alone = [Plant(v, t) for v, t in zip(rows, truths)]
    rng = np.random.default_rng(4)
    x = batch.initial_state(position=(0.0, 0.0, 1.0))
    xs = [p.initial_state(position=(0.0, 0.0, 1.0)) for p in alone]
    for _ in range(300):
        cmd = np.array([v.hover_speed() for v in rows])[:, None] * rng.uniform(0.9, 1.1, (3, 4))
        batch.step(x, cmd, out=x, steps=2)
        for i, p in enumerate(alone):
            p.step(xs[i], cmd[i:i + 1], out=xs[i], steps=2)
    assert not np.allclose(x[0], x[1])                     # the two types fly differently ...
    for i in range(3):                                     # ... and each as it does alone
        assert np.array_equal(x[i], xs[i][0]) and np.array_equal(batch.accel[i], alone[i].accel[0])
    assert np.array_equal(batch.wrench(x)[1], alone[1].wrench(xs[1])[0])


def test_a_noise_stream_per_vehicle_draws_what_the_vehicle_draws_alone():
    config = SensorConfig(sonar_noise=0.0)                 # a noiseless channel among noisy ones
    state = np.tile([0, 0, 1.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], (3, 1))
    accel = np.zeros((3, 3))
    seeds = [noise_seed(0, name) for name in ("a", "b", "c")]
    fleet = Sensors(config, 9.81, [np.random.default_rng(s) for s in seeds])
    two = Sensors(config, 9.81, [np.random.default_rng(s) for s in seeds[:2]])
    alone = [Sensors(config, 9.81, np.random.default_rng(s)) for s in seeds]
    for _ in range(3):
        q, rates, f = fleet.imu(state, accel)
        q2, rates2, _ = two.imu(state[:2], accel[:2])
        pos = fleet.odometry(state)[0]
        sonar = fleet.sonar(state)
        assert np.array_equal(rates[:2], rates2) and np.array_equal(q[:2], q2)
        for i, s in enumerate(alone):
            qa, ra, fa = s.imu(state[i:i + 1], accel[i:i + 1])
            assert np.array_equal(ra[0], rates[i]) and np.array_equal(fa[0], f[i]) and np.array_equal(qa[0], q[i])
            assert np.array_equal(s.odometry(state[i:i + 1])[0][0], pos[i])
            assert s.sonar(state[i:i + 1])[0] == sonar[i]
        two.odometry(state[:2]), two.sonar(state[:2])
    assert not np.array_equal(rates[0], rates[1])
    assert fleet.normal(3, (2,)).shape == (3, 2)
    with pytest.raises(ValueError, match="3 generators"):
        fleet.imu(state[:2], accel[:2])


def test_the_shipped_fleets_load():
    pair, four = load_fleet("pair"), load_fleet("four")
    assert [v.vehicle for v in pair.vehicles] == ["large", "small"] and pair.min_separation == 0.5
    assert four.names == ["q1", "q2", "q3", "q4"] and all(v.rotor_spread == 5.0 for v in four.vehicles)
    assert len({v.seed for v in four.vehicles}) == 4 and four.vehicles[1].absolute((1.5, 0, 1)) == [4.5, 0.0, 1]


BAD = [
    ("fleet: {vehicles: []}\n", ":1: 'fleet.vehicles': expected a non-empty list"),
    ("flock: {}\n", ":1: the file: unknown key 'flock' (known: fleet)"),
    ("fleet:\n  seed: -3\n  vehicles: [{name: a, vehicle: large}]\n", ":2: fleet: parameter 'seed': expected an int"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large}\n    - {name: a, vehicle: small}\n",
     ":4: vehicle 2: name 'a' is taken by the vehicle on line 3"),
    ("fleet:\n  vehicles:\n    - {name: Big, vehicle: large}\n", ":3: vehicle 1: name 'Big': expected [a-z][a-z0-9_]*"),
    ("fleet:\n  vehicles:\n    - {name: a}\n", ":3: vehicle 1: missing 'vehicle'"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large, start: [1, 2]}\n",
     ":3: vehicle 1: parameter 'start': expected a list of numbers of length 3"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large, wings: 2}\n", ":3: vehicle 1: unknown key 'wings'"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large, rotor_set: x, truth_file: t.yaml}\n",
     ":3: vehicle 1: give rotor_set or truth_file, not both"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large,\n       path: nothere.yaml}\n",
     ":4: vehicle 1: path: "),
    ("fleet:\n  vehicles:\n    - name: a\n      vehicle: large\n      waypoints:\n        - {id: P, x: 1, y: 0}\n",
     ":6: pose 1: missing 'z' [m]"),
    ("fleet:\n  vehicles:\n    - {name: a, vehicle: large, waypoints: [{x: 1, y: 0, z: 1}], path: p.yaml}\n",
     ":3: vehicle 1: give waypoints or path, not both"),
]


@pytest.mark.parametrize("text,needle", BAD, ids=[n for _, n in BAD])
def test_a_bad_fleet_file_is_refused_naming_the_line(tmp_path, text, needle):
    f = tmp_path / "f.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_fleet(f)
    assert str(exc.value).startswith(str(f)) and needle in str(exc.value), str(exc.value)


def test_inline_waypoints_and_a_path_file_are_relative_to_the_start(tmp_path):
    from quad_smc.stack.fleet import mission_overrides
    (tmp_path / "square.yaml").write_text("poses:\n  - {id: P, x: 1, y: 0, z: 1}\n  - {id: Q, x: 1, y: 1, z: 2}\n")
    f = tmp_path / "f.yaml"
    f.write_text("fleet:\n  vehicles:\n    - {name: a, vehicle: large, start: [2, 3, 0], waypoints: [{id: P, x: 1, "
                 "y: 0, z: 1}, {x: 0, y: -1, z: 1.5}]}\n    - {name: b, vehicle: small, start: [-4, 0, 90], path: "
                 "square.yaml}\n")
    a, b = load_fleet(f).vehicles
    assert a.waypoints == (("P", (1.0, 0.0, 1.0)), ("2", (0.0, -1.0, 1.5))) and b.waypoints[1][0] == "Q"
    p = mission_overrides(a)
    assert p["waypoints.x"] == [3.0, 2.0] and p["waypoints.y"] == [3.0, 2.0] and p["waypoints.z"] == [1.0, 1.5]
    assert mission_overrides(b)["waypoints.x"] == [-3.0, -3.0] and mission_overrides(b)["yaw_deg"] == 90.0


def test_a_fifth_vehicle_leaves_the_first_four_flights_as_they_were(tmp_path):
    four = (ROOT / "config" / "fleets" / "four.yaml").read_text()
    five = tmp_path / "five.yaml"
    five.write_text(four + "    - {name: q5, vehicle: small, rotor_spread: 5.0, start: [6.0, 0.0, 0.0]}\n")
    before, after = fly_fleet(load_fleet("four"), 6.0), fly_fleet(load_fleet(five), 6.0)
    assert after.fleet.names[:4] == before.fleet.names and len(after.outcomes) == 5
    for a, b in zip(before.outcomes, after.outcomes):
        for name in ("position", "euler", "command", "measured_euler", "rotor_speed"):
            assert np.array_equal(getattr(a.trace, name), getattr(b.trace, name)), name
    # the draws are each vehicle's own: four different rotor sets, four different noise streams
    assert len({tuple(s.truth.k) for s in before.scenarios}) == 4
    assert not np.array_equal(before.outcomes[0].trace.measured_euler, before.outcomes[1].trace.measured_euler)


def test_the_separation_watch_names_the_closest_pair_and_the_time_and_the_first_breach():
    t = np.array([0.0, 1.0, 2.0])
    pos = np.zeros((3, 3, 3))
    pos[:, 1, 0] = [3.0, 0.4, 2.0]                         # b comes within 0.4 m of a at 1 s
    pos[:, 2, 0] = [9.0, 9.0, 9.0]
    watch = SeparationWatch(["a", "b", "c"], 0.5)
    breaches = [watch.update(t[k], pos[k]) for k in range(3)]
    s = watch.closest
    assert s.pair == ("a", "b") and s.distance_m == pytest.approx(0.4) and s.at_s == 1.0
    assert breaches == [None, s, None] and watch.breach == s
    assert watch.reason(s) == "a and b within 0.40 m (min_separation 0.5 m)"


def test_simulate_fleet_pair_flies_both_vehicles_through_their_waypoints(tmp_path):
    out = subprocess.run([sys.executable, "-m", "quad_smc", "simulate", "--fleet", "pair", "--json",
                          "--timeseries", str(tmp_path / "pair.csv")], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["ok"] and [v["name"] for v in doc["vehicles"]] == ["large", "small"]
    for v in doc["vehicles"]:
        assert v["controller"] == "smc_oc" and [w["name"] for w in v["waypoints"]] == ["A", "B", "C", "D"]
        assert abs(v["roll_mean_deg"]) < 0.05 and abs(v["pitch_mean_deg"]) < 0.05, v
    small = doc["vehicles"][1]
    assert small["final_position_m"][0] == pytest.approx(3.0, abs=0.1)        # its path, from its own start
    assert doc["closest_pair"] == ["large", "small"] and doc["closest_approach_m"] > doc["min_separation_m"]
    with open(tmp_path / "pair.csv", newline="") as f:
        cases = {row["case"] for row in csv.DictReader(f)}
    assert cases == {"large", "small"}


def test_a_vehicle_flies_in_the_fleet_as_it_flies_alone():
    from quad_smc.offline.fleet import scenario_of
    from quad_smc.offline.simulation import run
    fleet = load_fleet("pair")
    together = fly_fleet(fleet, 6.0)
    alone = run(scenario_of(fleet.vehicles[1], 6.0)[0], record=True)
    assert np.array_equal(together.outcomes[1].trace.position, alone.trace.position)
    assert np.array_equal(together.outcomes[1].trace.command, alone.trace.command)


HOVERS = """fleet:
  min_separation: 1.0
  vehicles:
    - {name: a, vehicle: large, start: [0, 0, 0], mission: hover}
    - {name: b, vehicle: small, start: [2.2, 0, 0], mission: hover, faults: [FAULT]}
"""


def test_a_separation_breach_holds_every_tracker_and_fails_naming_the_pair(tmp_path):
    from quad_smc.offline.fleet import summary
    f = tmp_path / "gust.yaml"
    f.write_text(HOVERS.replace("FAULT", "'gust start=7 duration=2 fx=-2.5'"))     # b is blown towards a
    flight = fly_fleet(load_fleet(f), 12.0)
    assert flight.breach is not None and flight.breach.pair == ("a", "b") and flight.breach.distance_m < 1.0
    assert 7.0 < flight.breach.at_s < 9.5
    for out in flight.outcomes:
        tracker = out.tracker                                               # every tracker holds where it was
        assert tracker.mission.names[tracker.index[0]] == "hold" and tracker.mission.names[-1] == "hold"
    doc = summary(flight)
    assert not doc["ok"] and doc["failure"].startswith("separation breached: a and b came within")
    calm = tmp_path / "calm.yaml"                                           # the same without the gust: no breach
    calm.write_text(HOVERS.replace(", faults: [FAULT]", ""))
    quiet = fly_fleet(load_fleet(calm), 12.0)
    assert quiet.breach is None and quiet.separation.distance_m > 2.0 and summary(quiet)["ok"]


def test_missions_that_would_cross_are_refused_before_the_flight(tmp_path):
    f = tmp_path / "cross.yaml"
    f.write_text("fleet:\n  vehicles:\n    - {name: a, vehicle: large, start: [0, 0, 0]}\n"
                 "    - {name: b, vehicle: large, start: [0.75, -0.75, 0], mission: hover, hover: [0, 1.5, 1]}\n")
    with pytest.raises(ConfigError, match=r"missions would cross: a takeoff->A and b takeoff->hover come within "
                                          r"0\.00 m \(min_separation 0\.5 m; checked: the straight segments"):
        fly_fleet(load_fleet(f), 6.0)


def test_segment_distance():
    from quad_smc.stack.fleet import segment_distance
    p = lambda *c: np.array(c, float)  # noqa: E731
    assert segment_distance(p(0, 0, 0), p(2, 0, 0), p(1, -1, 1), p(1, 1, 1)) == pytest.approx(1.0)   # skew
    assert segment_distance(p(0, 0, 0), p(1, 0, 0), p(3, 0, 0), p(4, 0, 0)) == pytest.approx(2.0)   # in line
    assert segment_distance(p(0, 0, 0), p(0, 0, 0), p(0, 3, 0), p(0, 3, 4)) == pytest.approx(3.0)   # a point
    assert segment_distance(p(0, 0, 0), p(1, 0, 0), p(0, 1, 0), p(1, 1, 0)) == pytest.approx(1.0)   # parallel


def test_the_fleet_layouts_show_every_vehicle_on_documented_topics():
    import yaml
    from test_visualization import _documented_topics, foxglove_topics

    from quad_smc.stack.layouts import foxglove_layout, rviz_layout
    names, documented = ["large", "small"], _documented_topics()

    def as_one_vehicle(topic: str) -> str:                  # the fleet's topics are the simulator's, per name
        return next((f"/quad/{topic[len(n) + 2:]}" for n in names if topic.startswith(f"/{n}/")), topic)
    used = foxglove_topics(json.loads(foxglove_layout(names)))
    for name in names:
        assert {f"/{name}/visualization", f"/{name}/visualization/attitude_error", f"/{name}/mode"} <= used
    assert not any(t.startswith("/quad/") for t in used) and {as_one_vehicle(t) for t in used} <= documented
    rviz = yaml.safe_load(rviz_layout(names))["Visualization Manager"]
    shown = {d["Topic"]["Value"] for d in rviz["Displays"] if "Topic" in d}
    assert {"/large/visualization", "/small/visualization"} <= shown
    assert {as_one_vehicle(t) for t in shown} <= documented and rviz["Global Options"]["Fixed Frame"] == "odom"
