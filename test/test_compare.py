"""`quad-smc compare`: the paper's claims, at the acceptance bars, for every shipped vehicle (seed 0, 30 s).

The four span 33 g to 10 kg and fly with the same default gains: nothing in the core assumes a size.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import gains_file, load_gains
from quad_smc.offline import paper as compare
from quad_smc.offline.simulation import Scenario

pytestmark = pytest.mark.unit

VEHICLES = ("large", "small", "micro", "heavy")
# The bars, from the figures README.md and docs/controllers.md state for these runs (seed 0, 30 s), by a factor
# of 2: the runs are deterministic, so the factor is room for a numpy or platform change in the last digits of
# a mean of noisy samples, not for a regression of the law.
OC_MEAN_DEG = 2 * 0.006      # smc_oc roll and pitch: -0.003 .. -0.006 deg on the four vehicles
OC_ALT_M = 2 * 0.0003        # smc_oc altitude: +0.0002 .. +0.0003 m
SMC_OFFSET_DEG = 3.5 / 2     # smc keeps an offset: the larger axis 3.5 .. 4.5 deg on the four vehicles


def base(name):
    v = load_vehicle(name)
    return Scenario(v, load_gains(gains_file(name)), "smc_oc", sensors=load_sensor_config(), duration=30.0, seed=0)


@pytest.fixture(scope="module", params=VEHICLES)
def vehicle_name(request):
    return request.param


def rows_of(scenario, name):
    cases, outcomes = compare.run_scenario(scenario, base(name), record=False)
    return {(r["controller"], r["rotors"]): r for r in compare.results_rows(cases, outcomes)}


def test_rotors_scenario(vehicle_name):
    rows = rows_of("rotors", vehicle_name)
    same, mixed = rows["smc", "identical"], rows["smc", "nonidentical"]
    assert abs(same["roll_mean_deg"]) <= OC_MEAN_DEG and abs(same["pitch_mean_deg"]) <= OC_MEAN_DEG
    assert max(abs(mixed["roll_mean_deg"]), abs(mixed["pitch_mean_deg"])) >= SMC_OFFSET_DEG


def test_controllers_scenario(vehicle_name):
    rows = rows_of("controllers", vehicle_name)
    oc, smc = rows["smc_oc", "nonidentical"], rows["smc", "nonidentical"]
    assert abs(oc["roll_mean_deg"]) <= OC_MEAN_DEG and abs(oc["pitch_mean_deg"]) <= OC_MEAN_DEG
    assert abs(oc["alt_mean_m"]) <= OC_ALT_M
    assert max(abs(smc["roll_mean_deg"]), abs(smc["pitch_mean_deg"])) >= SMC_OFFSET_DEG
    assert all(r["stable"] for r in rows.values()) and len(rows) == 4
    assert oc["chattering"] <= 1.2 * smc["chattering"]


@pytest.mark.parametrize("name", ["large", "small", "heavy"])
def test_montecarlo_200_draws(name):
    # Not the micro vehicle: at +-5 % its step take-off tips over in most draws (docs/controllers.md).
    vehicle_name = name
    rows = {r["controller"]: r for r in compare.monte_carlo(base(vehicle_name), 200, controllers=("smc", "smc_oc"))}
    assert rows["smc_oc"]["share_within_0_1_deg"] >= 0.99
    assert rows["smc"]["share_within_0_1_deg"] < 0.5        # the offset the paper is about
    assert rows["smc_oc"]["draws"] == 200


def test_montecarlo_rows_do_not_depend_on_the_worker_count_nor_on_the_other_controllers():
    short = base("large").with_(duration=1.5, steady_from=0.5)
    one, two = (compare.monte_carlo(short, 12, jobs=j) for j in (1, 2))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "_offsets"} for r in rows]  # noqa: E731
    assert strip(one) == strip(two) and [r["controller"] for r in two] == list(compare.CONTROLLERS)
    assert all((a["_offsets"] == b["_offsets"]).all() for a, b in zip(one, two))
    alone = compare.monte_carlo(short, 12, controllers=("smc_oc",))
    assert strip(alone) == [r for r in strip(one) if r["controller"] == "smc_oc"]


def test_filter_smooths_what_the_controller_reads_and_its_commands():
    cases, outcomes = compare.run_scenario("filter", base("large").with_(duration=15.0), record=True)
    by = {(c.fields["controller"], c.fields["filter"]): o for c, o in zip(cases, outcomes)}
    for law in ("smc", "smc_oc"):
        raw, filtered = by[law, False], by[law, True]
        steady = raw.trace.t > 5.0
        std = [float(np.degrees(o.trace.measured_euler[steady, 0, 0]).std()) for o in (raw, filtered)]
        assert std[1] < 0.5 * std[0]
        assert filtered.results[0]["chattering"] < 0.3 * raw.results[0]["chattering"]
        assert abs(filtered.results[0]["roll_mean_deg"] - raw.results[0]["roll_mean_deg"]) < 0.05


def cli(*args):
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", *args], capture_output=True, text=True,
                          timeout=600)


def test_cli_json_is_one_object_with_documented_keys(tmp_path):
    out = cli("compare", "rotors", "--duration", "8", "--json", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["scenario"] == "rotors" and doc["vehicle"] == "large"
    keys = {"controller", "rotors", "roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m",
            "roll_rms_deg", "pitch_rms_deg", "chattering", "settling_s", "stable"}
    assert all(keys <= set(r) for r in doc["results"]) and len(doc["results"]) == 2
    assert {p.name for p in tmp_path.iterdir()} == {"rotors_large.png", "rotors_large.md", "rotors_large.csv"}
    assert (tmp_path / "rotors_large.png").stat().st_size > 20000


@pytest.mark.parametrize("args,needle", [
    (("compare", "rotors", "--vehicle", "nope"), "no vehicle named 'nope'"),
    (("compare", "rotors", "--duration", "2"), "--duration"),
    (("compare", "montecarlo", "--draws", "0"), "--draws"),
    (("compare", "rotors", "--model", "/nonexistent.yaml"), "/nonexistent.yaml: cannot read file"),
])
def test_cli_bad_input_is_one_clear_line(args, needle):
    out = cli(*args)
    assert out.returncode == 2
    assert needle in out.stderr and "Traceback" not in out.stderr
