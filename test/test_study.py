"""Offline scenario arguments (`compare`, `simulate`): every option reaches the flight, data comes out whole.

Each test runs the command line a researcher would type (`quad_smc.cli.main`, in this process: the JIT
kernels load once) and reads its `--json`.
"""
import contextlib
import io
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from quad_sim.config import files_read, read_param_file, stale_in_checkout
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.runtime import ControllerRuntime
from quad_smc.control.safety import SAFETY_SCHEMA, rate_refusal
from quad_smc.offline.timeseries import read

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[1]


def cli(*args, ok=(0,)):
    """``quad-smc ARGS`` run in this process: its exit code, stdout and stderr."""
    from quad_smc.cli import main
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(list(args))
        except SystemExit as exc:                 # argparse's own refusals
            code = exc.code
    out = SimpleNamespace(returncode=code, stdout=stdout.getvalue(), stderr=stderr.getvalue())
    assert out.returncode in ok, out.stderr[-3000:]
    return out


def rows(*args):
    doc = json.loads(cli("compare", *args, "--json").stdout)
    return doc, {r.get("case", r["controller"]): r for r in doc["results"]}


def test_identical_rotors_fly_every_controller_level():
    doc, by_case = rows("controllers", "--rotors", "identical")
    assert doc["rotors"] == "identical" and {r["rotors"] for r in doc["results"]} == {"identical"}
    assert len(by_case) == 4
    for r in by_case.values():
        assert abs(r["roll_mean_deg"]) <= 0.05 and abs(r["pitch_mean_deg"]) <= 0.05, r


def test_offset_cancellation_without_its_gain_is_the_conventional_smc():
    doc, by_case = rows("controllers", "--duration", "15", "--param", "attitude_controller:gains.smc_oc.C=[0,0,0,0]")
    smc, oc = by_case["smc"], by_case["smc_oc"]
    assert abs(smc["roll_mean_deg"]) > 1.0                         # nonidentical rotors: the offset is there
    for key in ("roll_mean_deg", "pitch_mean_deg"):
        assert oc[key] == pytest.approx(smc[key], abs=0.01)
    assert doc["params"] == ["attitude_controller:gains.smc_oc.C=[0,0,0,0]"]


def test_sensor_noise_and_truth_file_reach_the_flight(tmp_path):
    truth = tmp_path / "truth.yaml"
    v = load_vehicle("large")
    k = v.nominal.k * np.array([1.04, 0.97, 1.0, 1.0])
    truth.write_text("/**:\n  ros__parameters:\n    model:\n      k: %s\n      alpha: %s\n"
                     % (k.tolist(), v.nominal.alpha.tolist()))
    noisy = json.loads(cli("simulate", "--controller", "smc", "--duration", "10", "--json").stdout)
    quiet = json.loads(cli("simulate", "--controller", "smc", "--duration", "10", "--json",
                           "--param", "simulator:sensors.angle_noise_deg=0",
                           "--param", "simulator:sensors.gyro_noise_deg_s=0").stdout)
    assert quiet["roll_rms_deg"] != noisy["roll_rms_deg"]
    assert quiet["chattering"] < 0.7 * noisy["chattering"]     # the noise makes much of the chattering (0.56x)
    own = json.loads(cli("simulate", "--controller", "smc", "--duration", "10", "--json",
                         "--truth", str(truth)).stdout)
    assert own["rotors"] == str(truth) and str(truth.resolve()) in own["config_files"]
    assert abs(own["roll_mean_deg"] - noisy["roll_mean_deg"]) > 0.5


def test_spread_sets_the_width_of_the_random_rotor_sets():
    doc, _ = rows("montecarlo", "--draws", "8", "--duration", "8", "--spread", "0")
    none = {r["controller"]: r for r in doc["results"]}
    assert none["smc"]["rotors"] == "random +-0%"
    assert none["smc"]["abs_offset_max_deg"] < 0.1                     # nominal rotors, all of them
    doc, _ = rows("montecarlo", "--draws", "8", "--duration", "8", "--spread", "10")
    wide = {r["controller"]: r for r in doc["results"]}
    assert wide["smc"]["rotors"] == "random +-10%" and wide["smc"]["abs_offset_median_deg"] > 1.0


def test_gain_factors_are_the_ones_asked_for():
    doc, by_case = rows("gains", "--duration", "8", "--factors", "C=0,2")
    cs = [r for r in doc["results"] if r["gain"] == "C"]
    assert [r["factor"] for r in cs] == [0.0, 2.0]
    assert [r["factor"] for r in doc["results"] if r["gain"] == "lambda"] == [0.25, 1.0, 2.0]


@pytest.mark.parametrize("args,needle", [
    (["--param", "simulator:lockstep=false"], "not a parameter an offline flight takes from simulator"),
    (["--param", "attitude_controller:gains.smc.lambda=[1,2]"], "gains.smc.lambda"),
    (["--param", "recorder:x=1"], "expected NODE:NAME=VALUE"),
    (["--spread", "80"], "--spread: expected 0 to 50"),
    (["--rotors", "bent"], "no rotor set 'bent'"),
    (["--param", "attitude_controller:imu_rate=250.0"],
     "the IMU samples arrive at 500 Hz (by their stamps) but imu_rate is 250 Hz"),
    (["--param", "simulator:sensors.imu_rate=250.0"],            # the node's imu_rate stays 500, as over ROS
     "the IMU samples arrive at 250 Hz (by their stamps) but imu_rate is 500 Hz"),
])
def test_bad_scenario_arguments_are_refused_with_one_line_naming_them(args, needle):
    out = cli("simulate", "--duration", "6", *args, ok=(2,))
    assert needle in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_factors_are_for_the_gains_study():
    out = cli("compare", "controllers", "--factors", "C=0,1", ok=(2,))
    assert "only the gains study" in out.stderr


def test_the_timeseries_gives_back_the_summary_means(tmp_path):
    path = tmp_path / "flight.csv"
    s = json.loads(cli("simulate", "--duration", "8", "--timeseries", str(path), "--json").stdout)
    t = read(path)
    steady = t["t_s"] >= 5.0
    for axis in ("roll", "pitch", "yaw"):
        assert t[f"{axis}_error_deg"][steady].mean() == pytest.approx(s[f"{axis}_mean_deg"], rel=1e-9, abs=1e-12)
    assert t["altitude_error_m"][steady].mean() == pytest.approx(s["alt_mean_m"], rel=1e-9, abs=1e-12)
    # Every column a researcher needs, at every control step (500 Hz), for the whole flight.
    assert len(t["t_s"]) == 4000 and set(t["case"]) == {"smc_oc"}
    for name in ("roll_deg", "roll_estimated_deg", "roll_setpoint_deg", "altitude_m", "altitude_estimated_m",
                 "rotor_1_command_rad_s", "rotor_4_speed_rad_s", "oc_integral_roll", "saturated"):
        assert np.isfinite(t[name]).all(), name
    # The motor lag: the actual speed follows the command, never equals it while the command moves.
    assert np.abs(t["rotor_1_speed_rad_s"] - t["rotor_1_command_rad_s"]).max() > 1.0


def test_a_study_timeseries_has_every_case(tmp_path):
    path = tmp_path / "rotors.csv"
    doc, _ = rows("rotors", "--duration", "6", "--timeseries", str(path))
    t = read(path)
    assert list(dict.fromkeys(t["case"])) == ["smc, identical rotors", "smc, nonidentical rotors"]
    assert str(path) in doc["written"]


def test_the_waypoint_study_reaches_a_to_d_with_offset_cancellation():
    doc, by_case = rows("waypoints", "--duration", "40")
    oc = by_case["smc_oc"]
    assert oc["reached"] == "A B C D" and oc["flown_s"] < 40.0
    assert abs(oc["roll_mean_deg"]) <= 0.2 and abs(oc["pitch_mean_deg"]) <= 0.2
    assert max(abs(by_case["smc"]["roll_mean_deg"]), abs(by_case["smc"]["pitch_mean_deg"])) > 1.0


def test_every_summary_names_the_config_it_read():
    s = json.loads(cli("simulate", "--duration", "6", "--vehicle", "small", "--json").stdout)
    names = [Path(f).relative_to(ROOT / "config").as_posix() for f in s["config_files"]]
    assert names == ["vehicles/small.yaml", "controllers/small.yaml", "simulator.yaml"]
    text = cli("simulate", "--duration", "6").stdout
    assert "config: " in text and "simulator.yaml" in text


def test_an_edit_in_the_checkout_that_the_installed_tool_does_not_use_is_named(tmp_path):
    share, checkout = tmp_path / "share", tmp_path / "checkout"
    for root, text in ((share, "a: 1\n"), (checkout, "a: 2\n")):
        (root / "config" / "vehicles").mkdir(parents=True)
        (root / "config" / "simulator.yaml").write_text(text)
    (checkout / "package.xml").write_text("<package><name>quad_smc</name></package>")
    read_files = [share / "config" / "simulator.yaml"]
    notes = stale_in_checkout(read_files, share=share, cwd=checkout / "config")
    assert len(notes) == 1 and str(checkout / "config" / "simulator.yaml") in notes[0]
    (checkout / "config" / "simulator.yaml").write_text("a: 1\n")
    assert stale_in_checkout(read_files, share=share, cwd=checkout) == []
    assert stale_in_checkout(read_files, share=share, cwd=tmp_path) == []          # not in a checkout


def test_files_read_lists_each_file_once_in_order(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    for f in (a, b):
        f.write_text("/**:\n  ros__parameters:\n    x: 1\n")
    with files_read() as files:
        for f in (a, b, a):
            read_param_file(f)
    assert files == [a.resolve(), b.resolve()]


def test_arming_is_refused_when_the_imu_stamps_disagree_with_imu_rate():
    v = load_vehicle("large")
    from quad_sim.config import validate
    params = {**load_gains("large"), **validate(SAFETY_SCHEMA, {})}
    q, f = np.array([[1.0, 0, 0, 0]]), np.array([[0.0, 0.0, 9.81]])
    noise = np.random.default_rng(0).normal(0.0, 1e-3, (60, 1, 3))     # a real IMU never repeats itself
    now = int(58 / 250 * 1e9)

    def fed(imu_rate):
        rt = ControllerRuntime(v, params, imu_rate)
        assert math.isnan(rt.imu_hz)
        for n in range(60):
            if n % 10 != 9:                  # every tenth sample lost: the median interval still says 250 Hz
                rt.imu(n / 250, n / 250 * 1e9, q, noise[n], f)
        rt.sonar(now, now, np.array([-math.inf]))
        rt.setpoint(now * 1e-9, now, 0.0, (1.0, 0.0, 0.0, 0.0))
        return rt
    wrong, right = fed(500.0), fed(250.0)
    assert wrong.imu_hz == pytest.approx(250.0)
    assert "arrive at 250 Hz (by their stamps) but imu_rate is 500 Hz" in wrong.arm_refusal(now)
    assert right.arm_refusal(now) == ""
    assert rate_refusal(505.0, 500.0) == "" and rate_refusal(math.nan, 500.0) == ""
