"""Rotor identification: CSV logs, the simulator's thrust stand, closing the loop, in-flight estimate."""
import json
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from ros_harness import graph, node_cmd, params_file

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.offline.simulation import Scenario, run
from quad_smc.rotors.identification import asymmetry, asymmetry_from_integrals, load_rotor_model

TRUTH = load_vehicle("large").rotor_set("nonidentical")


def write_csv(path, k=TRUTH.k, alpha=TRUTH.alpha, noise=0.01, speed_col="speed_rad_s", thrust_col="thrust_n",
              per_rotor=30, seed=0):
    rng = np.random.default_rng(seed)
    lines = [f"rotor,{speed_col},{thrust_col},power_w"]
    scale = {"speed_rad_s": 1.0, "speed_rpm": 60 / (2 * np.pi)}[speed_col]
    tscale = {"thrust_n": 1.0, "thrust_kgf": 1 / 9.80665, "thrust_g": 1000 / 9.80665}[thrust_col]
    for r in range(4):
        for w in np.linspace(150, 700, per_rotor):
            f = k[r] * w * w * (1 + noise * rng.standard_normal())
            p = alpha[r] * w ** 3 * (1 + noise * rng.standard_normal())
            lines.append(f"{r + 1},{w * scale:.6f},{f * tscale:.8f},{p:.6f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def identify(*args):
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", "identify", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.unit
@pytest.mark.parametrize("speed_col,thrust_col", [("speed_rad_s", "thrust_n"), ("speed_rpm", "thrust_kgf"),
                                                  ("speed_rpm", "thrust_g")])
def test_csv_with_one_percent_noise_identifies_within_one_percent(tmp_path, speed_col, thrust_col):
    csv = write_csv(tmp_path / "stand.csv", speed_col=speed_col, thrust_col=thrust_col)
    out = identify(csv, "-o", tmp_path / "rotors.yaml", "--json", "--plot", tmp_path / "plots")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    rows = {r["rotor"]: r for r in doc["rotors"]}
    for i in range(4):
        r = rows[i + 1]
        assert r["k"] == pytest.approx(TRUTH.k[i], rel=0.01)
        assert r["alpha"] == pytest.approx(TRUTH.alpha[i], rel=0.01)
        assert r["samples"] == 30 and r["k_r2"] > 0.99 and 0 < r["k_stderr"] < 0.01 * r["k"]
    model = load_rotor_model(tmp_path / "rotors.yaml")          # what the controller loads
    assert np.allclose(model.k, [rows[i + 1]["k"] for i in range(4)])
    assert (tmp_path / "plots" / "identification_thrust.png").stat().st_size > 20000
    assert (tmp_path / "plots" / "identification_power.png").stat().st_size > 20000


BAD = {
    "missing column": ("rotor,speed_rad_s,power_w\n1,100,5\n", ":1: missing column for the thrust"),
    "non-numeric speed": (None, ":3: speed_rad_s 'fast' is not a number"),
    "non-positive speed": (None, ":3: speed_rad_s -5 must be positive"),
    "too few samples": ("rotor,speed_rad_s,thrust_n,power_w\n" + "".join(
        f"{r},{w},1.0,2.0\n" for r in (1, 2, 3, 4) for w in range(100, 100 + 10 * (3 if r == 2 else 6), 10)),
        "rotor 2 has 3 samples; at least 5"),
    "rotor outside the vehicle": (None, ":3: rotor 5 is outside the vehicle (rotors 1 to 4)"),
    "empty file": ("", "the file is empty"),
}


@pytest.mark.unit
@pytest.mark.parametrize("case", list(BAD))
def test_bad_csv_names_file_line_and_problem_and_writes_nothing(tmp_path, case):
    text, needle = BAD[case]
    path = tmp_path / "bad.csv"
    if text is None:
        good = write_csv(tmp_path / "good.csv").read_text().splitlines()
        fields = good[2].split(",")
        if case == "non-numeric speed":
            fields[1] = "fast"
        elif case == "non-positive speed":
            fields[1] = "-5"
        else:
            fields[0] = "5"
        good[2] = ",".join(fields)
        text = "\n".join(good) + "\n"
    path.write_text(text)
    out = identify(path, "-o", tmp_path / "out.yaml")
    assert out.returncode == 2
    assert str(path) in out.stderr and needle in out.stderr, out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "out.yaml").exists()


@pytest.mark.graph
def test_test_stand_and_param_identifier_within_one_percent(tmp_path):
    out_file = tmp_path / "identified.yaml"
    with graph(tmp_path) as g:
        g.start("test_stand", node_cmd("test_stand", params_file(tmp_path, "stand", {
            "real_time_factor": 10.0, "rotor_set": "nonidentical"})))
        g.start("param_identifier", node_cmd("param_identifier", params_file(tmp_path, "pid", {
            "use_sim_time": True, "output_file": str(out_file), "plot_dir": str(tmp_path / "plots")})))
        deadline = time.monotonic() + 120
        while not out_file.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert out_file.exists(), g.log("param_identifier") + g.log("test_stand")
    model = load_rotor_model(out_file)
    assert np.allclose(model.k, TRUTH.k, rtol=0.01)
    assert np.allclose(model.alpha, TRUTH.alpha, rtol=0.01)
    assert (tmp_path / "plots" / "identification_thrust.png").exists()


def scenario(law, **kw):
    v = load_vehicle("large")
    return Scenario(v, load_gains("large"), law, truth=TRUTH, sensors=load_sensor_config(), duration=30.0,
                    seed=0, **kw)


def stand_identified(tmp_path):
    """Identify the nonidentical rotors from the simulator's thrust stand (its default noise), as a user would."""
    csv = tmp_path / "stand.csv"
    assert subprocess.run([sys.executable, "-m", "quad_smc.cli", "stand", "-o", str(csv)], capture_output=True,
                          timeout=120).returncode == 0
    assert identify(csv, "-o", tmp_path / "rotors.yaml").returncode == 0
    return tmp_path / "rotors.yaml"


@pytest.mark.unit
def test_offline_stand_log_identifies_within_one_percent(tmp_path):
    model = load_rotor_model(stand_identified(tmp_path))
    assert np.allclose(model.k, TRUTH.k, rtol=0.01) and np.allclose(model.alpha, TRUTH.alpha, rtol=0.01)


@pytest.mark.unit
def test_conventional_smc_with_the_identified_model_has_no_offset(tmp_path):
    model_file = stand_identified(tmp_path)
    plain = run(scenario("smc")).results[0]
    identified = run(scenario("smc", model=load_rotor_model(model_file))).results[0]
    assert abs(plain["roll_mean_deg"]) > 1.0
    assert abs(identified["roll_mean_deg"]) <= 0.2 and abs(identified["pitch_mean_deg"]) <= 0.2
    cli = subprocess.run([sys.executable, "-m", "quad_smc.cli", "compare", "rotors", "--model", str(model_file),
                          "--json"], capture_output=True, text=True, timeout=300)
    rows = {r["rotors"]: r for r in json.loads(cli.stdout)["results"]}
    assert abs(rows["nonidentical"]["roll_mean_deg"]) <= 0.2


@pytest.mark.unit
def test_in_flight_asymmetry_estimate_within_15_percent_offline():
    v = load_vehicle("large")
    out = run(scenario("smc_oc", initial_altitude=1.0), record=True)
    tail = out.trace.t > 20.0
    estimate = asymmetry_from_integrals(v, out.trace.integral[tail, 0].mean(axis=0))
    assert np.allclose(estimate, asymmetry(v, TRUTH.k), rtol=0.15)


# ------------------------------------------------------------------ ESC throttle

CURVES = np.array([[60.0, 900.0, -250.0], [55.0, 880.0, -230.0], [65.0, 910.0, -260.0], [58.0, 895.0, -245.0]])


def throttle_stand_csv(path, noise=0.01, seed=1):
    """A stand log with a throttle column: speeds on known curves with 1 % noise, thrust and power from them."""
    rng = np.random.default_rng(seed)
    lines = ["rotor,throttle,speed_rad_s,thrust_n,power_w"]
    for r, curve in enumerate(CURVES, start=1):
        for u in np.linspace(0.1, 1.0, 19):
            for _ in range(5):
                w = (curve[0] + curve[1] * u + curve[2] * u * u) * (1 + noise * rng.standard_normal())
                lines.append(f"{r},{u:.4f},{w:.3f},{1.47e-5 * w * w:.5f},{2.4e-7 * w ** 3:.4f}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.unit
def test_identify_fits_each_rotors_speed_against_throttle_within_two_percent(tmp_path):
    from quad_smc.rotors.esc_curves import load_curves, speed_for_throttle, throttle_for_speed
    csv_path = throttle_stand_csv(tmp_path / "stand.csv")
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "identify", str(csv_path), "-o",
                          str(tmp_path / "rotors.yaml"), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    fitted = np.array(json.loads(out.stdout)["throttle_curves"])
    u = np.linspace(0.1, 1.0, 50)
    for truth, got in zip(CURVES, fitted):
        error = np.abs(speed_for_throttle(u, got) / speed_for_throttle(u, truth) - 1)
        assert error.max() < 0.02, error.max()
    # In the model file the controller loads (k and alpha as before), and inverted for a driver.
    model = yaml.safe_load((tmp_path / "rotors.yaml").read_text())["/**"]["ros__parameters"]["model"]
    curves = load_curves({"model.throttle_curve": model["throttle_curve"]})
    np.testing.assert_allclose(curves, fitted)
    load_rotor_model(tmp_path / "rotors.yaml")
    speeds = np.array([[speed_for_throttle(0.6, c) for c in curves]])
    np.testing.assert_allclose(throttle_for_speed(speeds, curves), 0.6, atol=1e-3)
    assert throttle_for_speed(np.array([0.0, 1e4, 0.0, 1e4]), curves).tolist() == [0.0, 1.0, 0.0, 1.0]   # clamped


@pytest.mark.unit
def test_a_throttle_outside_zero_to_one_names_its_line_and_outputs_follow_the_order(tmp_path):
    from quad_sim.config import ConfigError
    from quad_smc.rotors.esc_curves import to_outputs
    bad = throttle_stand_csv(tmp_path / "stand.csv")
    lines = bad.read_text().splitlines()
    lines[7] = lines[7].replace(lines[7].split(",")[1], "1.7", 1)
    bad.write_text("\n".join(lines) + "\n")
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "identify", str(bad), "-o", str(tmp_path / "m.yaml")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and f"{bad}:8: throttle 1.7 is outside 0..1" in out.stderr, out.stderr
    assert to_outputs([10.0, 20.0, 30.0, 40.0], [4, 2, 1, 3]).tolist() == [40.0, 20.0, 10.0, 30.0]   # PX4 quad-x
    with pytest.raises(ConfigError, match="expected each rotor number 1..4 once"):
        to_outputs([1.0] * 4, [1, 1, 2, 3])


@pytest.mark.unit
@pytest.mark.parametrize("value,ok", [(-1.0, True), (0.0, True), (0.3, True), (-0.5, False), (-0.999, False)])
def test_stand_noise_is_minus_one_for_automatic_or_at_least_zero(value, ok):
    """docs/interfaces.md: each instrument's noise is -1 (automatic) or >= 0; between them is a mistake."""
    from quad_sim.config import ConfigError, validate
    from quad_sim.test_stand import STAND_SCHEMA, TestStand
    from quad_sim.vehicle import load_vehicle
    v = load_vehicle("large")
    params = {**validate(STAND_SCHEMA, {}), "thrust_noise": value}
    if ok:
        stand = TestStand(v, v.nominal, params, np.random.default_rng(0))
        assert stand.p["thrust_noise"] == pytest.approx(value if value >= 0 else 0.0025 * float(np.mean(v.nominal.k))
                                                        * v.rotor_speed_max ** 2)
    else:
        with pytest.raises(ConfigError, match=r"test_stand.thrust_noise': expected -1 \(automatic\) or at least 0"):
            TestStand(v, v.nominal, params, np.random.default_rng(0))
